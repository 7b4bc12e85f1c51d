"""The fault campaign on vcan (issue 14, Deliver 3; docs/campaign.md): ``tools/campaign``'s
processes mode, ``mecanum-drive sim`` and ``mecanum-drive run`` as separate processes on the
kernel's bus, the scenarios of config/campaign.yaml marked ``hil: true``.

Cost decides which: each child spends 30-60 s importing in the emulated guest, so the two start
once, and the scenarios run in sequence against them (each clears the faults and re-arms
first), the daemon's SIGKILL last (it ends the daemon, whose restart would cost another start).
Chosen are ones that need separate processes or a kernel bus and whose outcome does not hang
on the guest's speed: an e-stop frame on the bus, bus-off (an error frame through SocketCAN's
error filter), the daemon stopped and continued, the daemon killed.  ``tools/campaign --mode
processes`` runs all the rest on demand.  Both children run with ``drive_rig.GUEST_OVERRIDES``.

What is checked here is each row's behaviour: the state, the reason, and every wheel at rest in
the end.  Its time against the bound is printed in the table but not asserted: the emulated
guest runs 10-30x slower than real time and its loop misses cycles (in the VM, 2026-12-17:
e-stop frame to rest 525 ms against a 66 ms bound, SIGKILL 5.37 s against 5.12 s; a silent
board and a killed client, left out since, missed theirs by seconds).  The bounds are checked
where real time holds: the campaign in process (tests/campaign) and on a native vcan
(``tools/campaign --mode processes -i socketcan -c vcan0``).  A row is not measured again here
(a retry only re-measures time).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import pytest
from drive_rig import REPO_ROOT, write_guest_config

from tests.campaign import campaign_tool

pytestmark = pytest.mark.vcan

tool: Any = campaign_tool.load()
CAMPAIGN = tool.load_campaign(tool.DEFAULT_SCENARIOS)
HIL_SCENARIOS = [s for s in CAMPAIGN.scenarios if s.hil and "processes" in s.modes]
#: The interpreter the children run with (as tests/hil/conftest.py's).
PYTHON = (
    str(REPO_ROOT / ".venv" / "bin" / "python")
    if (REPO_ROOT / ".venv" / "bin" / "python").exists()
    else sys.executable
)
#: The guest runs 10-30x slower than a host: the campaign's own waits (arming, reaching speed,
#: watching) are this much longer; the bounds are not (they are the configuration's).
GUEST_TIMEOUT_SCALE = 10.0
#: The simulator's tick and truth rate in the guest (docs/hil.md: 1 kHz does not keep real time).
#: Each truth line costs the simulator about 1 ms of a host's CPU, 10-20 ms in the guest: 50 Hz
#: took most of a guest CPU.  The rows' times (0.1 s steps at 10 Hz) are not asserted here.
SIM_TICK_HZ = 20.0  # (as test_drive_scenarios.py)
TRUTH_RATE_HZ = 10.0
#: The campaign polls the daemon's state every 10-20 ms, each time a new connection and a health
#: snapshot: in the guest that took a whole CPU (the daemon's), and everything else waited.  Ten
#: times slower polls measure the rows' times (not asserted here) to 0.1-0.2 s.
POLL_SCALE = 10.0
#: A problem of the row's time alone (``tools/campaign``'s check: "... after X s > bound Y s").
TIME_ONLY = re.compile(r"after [0-9.]+ s > bound [0-9.]+ s$")


@pytest.fixture(scope="module")
def rows(vcan_channel: str, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Run the HIL scenarios once; their rows by name (and the children's log tails)."""
    tool.MAX_RETRIES = 0  # retries re-measure time, which the VM cannot keep (docstring)
    workdir = tmp_path_factory.mktemp("campaign")
    config = write_guest_config(workdir / "robot.yaml")
    target = tool.ProcessTarget(
        config,
        workdir,
        interface="socketcan",
        channel=vcan_channel,
        sim_tick_hz=SIM_TICK_HZ,
        truth_rate_hz=TRUTH_RATE_HZ,
        seed=CAMPAIGN.seed,
        startup_timeout_s=300.0,
        python=PYTHON,
        poll_scale=POLL_SCALE,
    )
    campaign = tool.Campaign(CAMPAIGN.name, CAMPAIGN.seed, CAMPAIGN.drive, tuple(HIL_SCENARIOS))
    try:
        results = tool.run_campaign(
            target, campaign, timeout_scale=GUEST_TIMEOUT_SCALE, progress=print
        )
    finally:
        target.close()
    report = tool.table(results)
    print(report)
    logs = "\n".join(
        f"--- {label} (last 30 lines)\n" + "\n".join(_tail(workdir / f"{label}.log", 30))
        for label in ("sim", "daemon")
    )
    return {"rows": {r.scenario: r for r in results}, "report": report, "logs": logs}


def _tail(path: Path, n: int) -> list[str]:
    if not path.exists():
        return ["(no log)"]
    return path.read_text(encoding="utf-8", errors="replace").splitlines()[-n:]


def test_campaign_vcan_has_the_scenarios_that_need_processes() -> None:
    names = {s.name for s in HIL_SCENARIOS}
    assert {"daemon SIGSTOP / SIGCONT", "daemon SIGKILL", "bus-off"} <= names
    assert HIL_SCENARIOS[-1].name == "daemon SIGKILL"  # it ends the daemon: last


@pytest.mark.parametrize("name", [s.name for s in HIL_SCENARIOS])
def test_campaign_vcan_row_ends_in_its_state_and_reason(rows: dict[str, Any], name: str) -> None:
    row = rows["rows"].get(name)
    assert row is not None, f"{name}: no row\n{rows['report']}"
    problems = [p for p in tool.check(row) if not TIME_ONLY.search(p)]
    assert not problems, f"{name}: {problems}\n{rows['report']}\n{rows['logs']}"
