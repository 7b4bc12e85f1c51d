"""``tools/campaign`` as a module, for the tests that run it or check its pieces (it is a script
without a ``.py`` suffix, as the other tools under ``tools/``)."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

TOOL = Path(__file__).resolve().parents[2] / "tools" / "campaign"


def load() -> ModuleType:
    """Import ``tools/campaign`` once per process (as ``campaign_tool``)."""
    if "campaign_tool" in sys.modules:
        return sys.modules["campaign_tool"]
    loader = importlib.machinery.SourceFileLoader("campaign_tool", str(TOOL))
    spec = importlib.util.spec_from_loader("campaign_tool", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["campaign_tool"] = module  # dataclasses look their module up while defining
    loader.exec_module(module)
    return module
