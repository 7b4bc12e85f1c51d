"""Optional real-time set-up of the control thread: SCHED_FIFO, memory locking, gc.freeze().

Each step is attempted only when configured, and its outcome (done, or why not) is reported, so
the operator knows what the loop really runs with.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

from mecanum_drive.config import ControlConfig

_MCL_CURRENT = 1
_MCL_FUTURE = 2


@dataclass(frozen=True, slots=True)
class RealtimeReport:
    """What the real-time set-up achieved, one line per item."""

    scheduler: str
    memory_lock: str
    gc_freeze: str

    def lines(self) -> list[str]:
        """Human-readable lines for the start-up log."""
        return [
            f"scheduler: {self.scheduler}",
            f"memory lock: {self.memory_lock}",
            f"gc.freeze: {self.gc_freeze}",
        ]


def set_fifo_priority(priority: int | None) -> str:
    """Put the *calling thread* under SCHED_FIFO at ``priority``; describe the outcome."""
    if priority is None:
        return "SCHED_OTHER (control.realtime_priority is null)"
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER (SCHED_FIFO not available on this platform)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (
            f"SCHED_OTHER (SCHED_FIFO {priority} not permitted: needs CAP_SYS_NICE or an rtprio "
            "limit, e.g. LimitRTPRIO= in the systemd unit)"
        )
    except OSError as exc:
        return f"SCHED_OTHER (SCHED_FIFO {priority} failed: {exc})"
    return f"SCHED_FIFO priority {priority}"


def lock_memory(enabled: bool) -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE) when enabled; describe the outcome."""
    if not enabled:
        return "off (control.lock_memory is false)"
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return "failed (libc not found)"
    libc = ctypes.CDLL(libc_name, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f"failed ({os.strerror(err)}; needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)"
    return "mlockall(MCL_CURRENT | MCL_FUTURE)"


def freeze_gc(enabled: bool) -> str:
    """gc.collect() then gc.freeze(): start-up objects leave the collector's generations."""
    if not enabled:
        return "off (control.gc_freeze is false)"
    gc.collect()
    gc.freeze()
    return f"frozen {gc.get_freeze_count()} objects"


def apply_realtime(control: ControlConfig) -> RealtimeReport:
    """Apply what ``control`` asks for, from the control thread, after start-up."""
    return RealtimeReport(
        scheduler=set_fifo_priority(control.realtime_priority),
        memory_lock=lock_memory(control.lock_memory),
        gc_freeze=freeze_gc(control.gc_freeze),
    )
