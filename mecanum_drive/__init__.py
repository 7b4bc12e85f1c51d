"""mecanum-drive: a bridge between a robot computer and four CAN wheel boards of a mecanum robot."""

from __future__ import annotations

__version__ = "0.1.0"
