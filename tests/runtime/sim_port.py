"""A hardware port over the simulated boards with explicit time: no bus, no thread.

The loop's cycles, the boards and the host's receive path run on one clock the test moves
forward: :meth:`SimPort.run_until` steps the simulated robot in 1 ms steps and hands every frame
the boards send to the one receive path (:class:`~mecanum_drive.bus.receiver.FrameReceiver`),
stamped with the step's time as its bus time, as a live port would; what the loop sends goes to
the boards at the port's time.  A test can hang the reader (frames wait, its heartbeat stops),
stop the whole host (frames wait for the reader, nothing runs), or make every send fail.
"""

from __future__ import annotations

from collections.abc import Sequence

import can

from firmware_proto.codec import Codec, default_codec
from firmware_proto.messages import Message
from mecanum_drive.bus.port import RxSnapshot
from mecanum_drive.bus.receiver import FrameReceiver, TxCounters
from mecanum_drive.config import RobotConfig
from mecanum_drive.runtime.loop import DriveLoop
from mecanum_drive.sim.robot import SimulatedRobot

STEP_S = 0.001


class SimPort:
    """:class:`~mecanum_drive.bus.port.DriveHardware` over :class:`SimulatedRobot`.

    :param board_codec: the codec the boards use (one whose ``protocol_version`` was changed
        makes boards of another protocol major).
    """

    def __init__(self, cfg: RobotConfig, *, board_codec: Codec | None = None) -> None:
        self.cfg = cfg
        self.codec = default_codec()
        self.robot = SimulatedRobot(cfg, codec=board_codec)
        self.receiver = FrameReceiver(cfg)
        self.tx = TxCounters()
        self.now = 0.0
        self.heartbeat = 0.0
        self.reader_hung = False
        self.send_fails = False
        #: Frames on the bus the reader has not read yet (bus time, frame).
        self.queue: list[tuple[float, can.Message]] = []
        self.robot.step(0.0)

    def run_until(self, t: float, *, read: bool = True) -> None:
        """The boards run to ``t``; the reader reads what they sent (unless hung or ``read``
        is False: the host process is stopped)."""
        while self.now + STEP_S <= t + 1e-12:
            self.now += STEP_S
            for frame in self.robot.step(self.now):
                msg = can.Message(
                    arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False
                )
                self.queue.append((self.now, msg))
            if read and not self.reader_hung:
                self.drain()

    def drain(self, count: int | None = None) -> None:
        """The reader reads ``count`` waiting frames (all: None) now."""
        take = self.queue if count is None else self.queue[:count]
        for stamp, msg in take:
            self.receiver.receive(msg, self.now, stamp)
        self.queue = [] if count is None else self.queue[count:]
        self.heartbeat = self.now

    def inject_error_frame(self, arbitration_id: int, data: bytes = b"") -> None:
        """A SocketCAN error frame, read now."""
        self.receiver.receive(
            can.Message(arbitration_id=arbitration_id, data=data, is_error_frame=True), self.now
        )

    # -- the port --------------------------------------------------------------------------------

    def send(self, messages: Sequence[Message]) -> int:
        if self.send_fails:
            self.tx.send_errors += len(messages)
            self.tx.last_error = "send: [Errno 100] Network is down"
            return 0
        for message in messages:
            arbitration_id, data = self.codec.encode(message)
            self.robot.receive(self.now, arbitration_id, data)
        self.tx.frames_sent += len(messages)
        return len(messages)

    def snapshot(self) -> RxSnapshot:
        return self.receiver.snapshot(self.heartbeat, self.tx)

    def close(self) -> None:
        pass

    # -- helpers ---------------------------------------------------------------------------------

    def max_wheel_speed_radps(self) -> float:
        """The fastest wheel's true speed (the simulator's ground truth)."""
        return max(abs(w.speed_radps) for w in self.robot.truth().wheels)


def cycle(loop: DriveLoop, port: SimPort, dt_s: float = 0.01, **run: bool) -> None:
    """One control cycle ``dt_s`` after the last (the boards and the reader run first)."""
    port.run_until(port.now + dt_s, **run)
    loop.run_cycle(port.now)
