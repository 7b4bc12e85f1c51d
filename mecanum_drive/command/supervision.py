"""Windowed supervision of the boards' cyclic frames: one judge per board and message.

Each cyclic stream (``WheelFeedback`` and ``WheelStatus`` of every board, ``ImuYawRate`` when an
IMU is configured) has a :class:`StreamRule` (expected period, tolerance, consecutive-miss
budget, largest counter step, an error window) and a state as in AUTOSAR E2E's state machine:

* ``NODATA``: nothing received yet;
* ``INIT``: frames arrive, fewer than :data:`MIN_OK_FRAMES` in sequence so far (after start or
  after INVALID): not yet trusted to arm on;
* ``VALID``: frames arrive on time and in sequence;
* ``INVALID``: a rule tripped (see below); feeds the FAULT decision with a
  :class:`~mecanum_drive.command.reasons.Reason` naming the board, the message and the rule.

Two rules:

* **Deadline** (CANopen heartbeat consumer, 1.5 periods by default, plus a small budget): a
  frame is due ``(1 + tolerance) * period`` after the previous one, and every further period
  without one is one more miss; more than ``miss_budget`` misses in a row is INVALID.  Frames
  that arrive but are refused by the codec (CRC, length) or repeat their alive counter do not
  count as arrived; the reason then names them (``frames corrupt``, ``counter stuck``), since
  they are the cause.
* **Window** (AUTOSAR E2E MaxDeltaCounter and its error window): each arrival is in sequence,
  or an error: a repeated counter, a refused frame, or a counter step more than
  ``max_counter_delta - 1`` frames beyond what the time since the previous frame explains.
  More than ``max_window_errors`` errors among the last ``window_frames`` arrivals is INVALID.

**Whose time.**  Never the host's clock: a host that is late (a stalled process, a backlog in
the receive queue, a receive thread reading a burst) must not blame a board.  Two witnesses
must agree that a deadline passed:

* the **bus time** (:attr:`Supervisor.reference_s`): the newest bus timestamp at which some
  stream delivered a frame *on its own schedule* (its gap to that stream's previous frame
  within ``1 +- tolerance`` periods).  Frames that end a gap are catching up and do not move
  it;
* the **other boards' counters**: how many periods the same message of the other boards
  advanced since this stream's last frame (the :data:`WITNESSES`-th most advanced, so that one
  board that rebooted or jumped cannot move it).  Counters count the senders' own slots: when
  one thread late for all four boards (the simulator) sends them in bursts stamped when they
  leave, the counters still say how much of the boards' time passed.

A counter step is likewise explained by the bus time or by the same step of the other boards'
counters; it is judged once they had one period of bus time to show it.

The receive path hands over :class:`Arrival` records (sequence-numbered, from any thread); the
control cycle calls :meth:`Supervisor.observe` with them.  Pure: no clock, no threads.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from mecanum_drive.command import reasons
from mecanum_drive.command.reasons import Reason
from mecanum_drive.config import RobotConfig, StreamSupervisionConfig
from mecanum_drive.core.wheels import WHEEL_ORDER, Wheel

#: Arrivals in sequence, on time, that take a stream from INIT to VALID.
MIN_OK_FRAMES = 2
#: Values of the alive counter (the DBC's 4-bit ``Counter``).
COUNTER_MODULUS = 16
#: The same message of how many other boards must have moved on for a deadline to pass, or to
#: explain a counter step (the second most advanced of three: one cannot do it alone).
WITNESSES = 2


class StreamKind(enum.StrEnum):
    """A supervised cyclic message, by its DBC name."""

    FEEDBACK = "WheelFeedback"
    STATUS = "WheelStatus"
    IMU = "ImuYawRate"


class StreamState(enum.StrEnum):
    """A stream's state (AUTOSAR E2E state machine's names)."""

    NODATA = "NODATA"
    INIT = "INIT"
    VALID = "VALID"
    INVALID = "INVALID"


#: A stream: its message and its sender (None for the IMU, which has no wheel).
StreamKey = tuple[StreamKind, Wheel | None]


@dataclass(frozen=True, slots=True)
class Arrival:
    """One frame of a supervised stream, as the receive path saw it.

    :param seq: the receive path's running number (the handover is a window of recent ones).
    :param kind: the message.
    :param wheel: the sending board (None: the IMU).
    :param stamp_s: when the frame was on the bus (the bus's timestamp where plausible, else
        when it was read), monotonic s.
    :param counter: its alive counter (None when the frame was refused).
    :param error: why the codec refused it (its error class name), or None.
    """

    seq: int
    kind: StreamKind
    wheel: Wheel | None
    stamp_s: float
    counter: int | None
    error: str | None = None

    @property
    def key(self) -> StreamKey:
        """The stream the frame belongs to."""
        return (self.kind, self.wheel)


@dataclass(frozen=True, slots=True)
class StreamRule:
    """What one stream is held to (from :class:`~mecanum_drive.config.StreamSupervisionConfig`
    with the period filled in).

    :param period_s: expected period, s.
    :param tolerance: fraction of a period a frame may be late before the first miss.
    :param miss_budget: further periods missed in a row still tolerated.
    :param max_counter_delta: largest counter step beyond what the time gap explains (+1).
    :param window_frames: arrivals over which errors are counted.
    :param max_window_errors: errors tolerated within the window.
    """

    period_s: float
    tolerance: float
    miss_budget: int
    max_counter_delta: int
    window_frames: int
    max_window_errors: int

    @classmethod
    def from_config(cls, cfg: StreamSupervisionConfig, period_s: float) -> StreamRule:
        """The rule of ``cfg``, with ``period_s`` where ``cfg.period_s`` is None."""
        return cls(
            period_s=cfg.period_s if cfg.period_s is not None else period_s,
            tolerance=cfg.tolerance,
            miss_budget=cfg.miss_budget,
            max_counter_delta=cfg.max_counter_delta,
            window_frames=cfg.window_frames,
            max_window_errors=cfg.max_window_errors,
        )

    @property
    def detection_s(self) -> float:
        """How long after its last frame a silent stream is INVALID, at the latest reference
        time: ``(1 + tolerance + miss_budget) * period`` (plus the time until another stream's
        frame moves the reference past it)."""
        return (1.0 + self.tolerance + self.miss_budget) * self.period_s


@dataclass(frozen=True, slots=True)
class StreamVerdict:
    """A stream's state at the reference time (what the health shows per board and message).

    :param missed: deadlines missed in a row now.
    :param window_errors: errors among the last ``window_frames`` arrivals.
    :param problem: why the stream is INVALID (or, in INIT, why it is not yet VALID).
    """

    state: StreamState
    missed: int = 0
    window_errors: int = 0
    frames: int = 0
    problem: Reason | None = None


class _ErrorKind(enum.Enum):
    REPEATED = "repeated counter"
    JUMP = "counter jump"
    REFUSED = "refused frame"


@dataclass(frozen=True, slots=True)
class _Step:
    """A counter step the bus time does not explain, waiting for the other boards' counters.

    :param mark: the other streams' counter clocks at this stream's previous good frame.
    """

    arrival: Arrival
    delta: int
    mark: Mapping[StreamKey, float]


class StreamSupervisor:
    """The state of one stream (see the module docstring).

    :param source: how reasons name the sender (the wheel's name, or ``imu``).
    """

    def __init__(self, kind: StreamKind, source: str, rule: StreamRule) -> None:
        self.kind = kind
        self.source = source
        self.rule = rule
        self._state = StreamState.NODATA
        self._last_good_s: float | None = None
        self._last_counter: int | None = None
        #: The periods this stream's counter advanced since start (its own clock), s.
        self.clock_s = 0.0
        self._ok_run = 0
        self._frames = 0
        self._window: deque[_ErrorKind | None] = deque(maxlen=rule.window_frames)
        self._window_errors = 0
        #: The last verdict, and whether anything it says may have changed since.
        self._verdict = StreamVerdict(StreamState.NODATA)
        self._changed = True
        #: Frames since the last good one that did not count as arrived, by what was wrong.
        self._refused_since_good: dict[str, int] = {}
        self._repeats_since_good = 0
        self._problem: Reason | None = None
        #: The problem of an INVALID since the last :meth:`judge`, even if frames in sequence
        #: took the stream back to INIT meanwhile: the cycle must still see it.
        self._tripped: Reason | None = None
        self._missed = 0
        self.pending: list[_Step] = []

    @property
    def state(self) -> StreamState:
        """The state after the latest :meth:`arrive` or :meth:`judge`."""
        return self._state

    @property
    def last_good_s(self) -> float | None:
        """Bus time of the latest frame that counted as arrived (None: none yet)."""
        return self._last_good_s

    def arrive(self, arrival: Arrival, mark: Mapping[StreamKey, float]) -> bool:
        """Take one frame; return whether it was good and on this stream's own schedule (a
        bus time the reference may move to).  Its deadline is judged by :meth:`judge`.

        :param mark: the other streams' counter clocks now (kept with a step the bus time does
            not explain, for :meth:`resolve`).
        """
        self._frames += 1
        self._changed = True
        if arrival.error is not None or arrival.counter is None:
            kind = arrival.error or "refused"
            self._refused_since_good[kind] = self._refused_since_good.get(kind, 0) + 1
            self._record(_ErrorKind.REFUSED, arrival)
            return False
        counter = arrival.counter
        previous_s, previous_counter = self._last_good_s, self._last_counter
        if previous_counter is not None and counter == previous_counter:
            self._repeats_since_good += 1
            self._record(_ErrorKind.REPEATED, arrival)
            return False
        rule = self.rule
        period = rule.period_s
        on_schedule = False
        explained = True
        if previous_s is not None and previous_counter is not None:
            gap_s = arrival.stamp_s - previous_s
            delta = (counter - previous_counter) % COUNTER_MODULUS
            slots = max(1, round(gap_s / period))
            # A counter may have wrapped within a long gap: its step says nothing then.
            wrapped = slots + rule.max_counter_delta >= COUNTER_MODULUS
            explained = wrapped or delta <= slots + rule.max_counter_delta - 1
            if not explained:
                self.pending.append(_Step(arrival, delta, mark))
            low, high = (1.0 - rule.tolerance) * period, (1.0 + rule.tolerance) * period
            on_schedule = explained and low <= gap_s <= high
            self.clock_s += (slots if wrapped else delta) * period
        # Bus stamps of one sender do not run backwards; a reader-stamped frame might.
        stamp_s = arrival.stamp_s
        self._last_good_s = stamp_s if previous_s is None else max(stamp_s, previous_s)
        self._last_counter = counter
        self._refused_since_good.clear()
        self._repeats_since_good = 0
        self._missed = 0
        if explained:
            self._record(None, arrival)
        return on_schedule

    def resolve(self, step: _Step, *, error: bool) -> None:
        """Judge a counter step that waited for the other boards (:meth:`Supervisor.observe`)."""
        self._record(_ErrorKind.JUMP if error else None, step.arrival)

    def _record(self, error: _ErrorKind | None, arrival: Arrival) -> None:
        """Count an arrival in the window and move the state machine."""
        if self._state is StreamState.INVALID and error is None and self._problem is not None:
            if self._problem.rule in (reasons.COUNTER_JUMPS, reasons.FRAMES_CORRUPT):
                # A window rule tripped: a fresh window, the stream proves itself again.
                self._window.clear()
                self._window_errors = 0
            self._state = StreamState.INIT
            self._problem = None
            self._ok_run = 0
        window = self._window
        if len(window) == window.maxlen and window[0] is not None:
            self._window_errors -= 1  # about to fall out of the window
        window.append(error)
        self._changed = True
        if error is not None:
            self._window_errors += 1
        errors = self._window_errors
        if error is not None:
            self._ok_run = 0
            if errors > self.rule.max_window_errors:
                self._invalid(self._window_reason(error, errors, arrival))
            return
        if self._state is StreamState.INVALID:
            return  # a deadline verdict stands until the stream has frames again (above)
        self._ok_run += 1
        if self._state is StreamState.NODATA:
            self._state = StreamState.INIT
        if self._state is StreamState.INIT and self._ok_run >= MIN_OK_FRAMES:
            self._state = StreamState.VALID

    def _window_reason(self, error: _ErrorKind, errors: int, arrival: Arrival) -> Reason:
        rule = self.rule
        counts = {k: sum(1 for e in self._window if e is k) for k in _ErrorKind}
        detail = (
            f"{errors} errors in the last {len(self._window)} frames > max_window_errors "
            f"{rule.max_window_errors} ("
            + ", ".join(f"{n} {k.value}" + ("s" if n != 1 else "") for k, n in counts.items() if n)
            + ")"
        )
        if error is _ErrorKind.REFUSED:
            kinds = ", ".join(f"{n} {k}" for k, n in sorted(self._refused_since_good.items()))
            detail += f"; refused since the last good frame: {kinds}"
            return Reason(self.source, reasons.FRAMES_CORRUPT, self.kind.value, detail)
        if error is _ErrorKind.REPEATED:
            return Reason(self.source, reasons.COUNTER_STUCK, self.kind.value, detail)
        detail += (
            f"; counter {arrival.counter} a step beyond max_counter_delta "
            f"{rule.max_counter_delta}, which neither the bus time nor the other boards explain"
        )
        return Reason(self.source, reasons.COUNTER_JUMPS, self.kind.value, detail)

    def _invalid(self, problem: Reason) -> None:
        self._changed = True
        if self._state is not StreamState.INVALID:
            self._problem = problem
            if self._tripped is None:
                self._tripped = problem
        self._state = StreamState.INVALID
        self._ok_run = 0

    @property
    def needs_judging(self) -> bool:
        """Whether :meth:`judge` may say something new without being overdue (frames came,
        a verdict changed, deadlines were being missed)."""
        return self._changed or self._tripped is not None or self._missed != 0

    def overdue(self, reference_s: float | None) -> bool:
        """Whether the bus time ``reference_s`` is past this stream's first deadline (only
        then does :meth:`judge` need the witnesses)."""
        last = self._last_good_s
        rule = self.rule
        return (
            reference_s is not None
            and last is not None
            and reference_s - last > (1.0 + rule.tolerance) * rule.period_s
        )

    def judge(self, reference_s: float | None, witness_s: float | None = None) -> StreamVerdict:
        """Judge the deadline at the bus time ``reference_s`` (None: no reference yet).

        :param witness_s: how far the other boards' counters advanced since this stream's last
            good frame (s; None: no witnesses).  A deadline has passed only when the bus time
            *and* the witnesses say so.
        """
        rule = self.rule
        last = self._last_good_s
        missed = 0
        if reference_s is not None and last is not None and reference_s > last:
            silent_s = reference_s - last
            if witness_s is not None:
                silent_s = min(silent_s, witness_s)
            late_s = silent_s - rule.tolerance * rule.period_s
            # Deadlines fall at last + (k + tolerance) periods, k = 1, 2, ...
            missed = int(late_s // rule.period_s) if late_s > rule.period_s else 0
            if missed > rule.miss_budget:
                self._invalid(self._deadline_reason(missed, reference_s - last))
        if missed != self._missed:
            self._missed = missed
            self._changed = True
        if not self._changed and self._tripped is None:
            return self._verdict  # (a frozen value: nothing it says has changed)
        self._changed = False
        state, problem = self._state, self._problem
        if self._tripped is not None and state is not StreamState.INVALID:
            state, problem = StreamState.INVALID, self._tripped
        self._tripped = None
        if problem is None and state is StreamState.INIT:
            problem = Reason(
                self.source,
                reasons.STARTING,
                self.kind.value,
                f"INIT: {self._ok_run} of {MIN_OK_FRAMES} frames in sequence",
            )
        self._verdict = StreamVerdict(
            state, self._missed, self._window_errors, self._frames, problem
        )
        if state is not self._state:  # a trip already over: the next verdict is the state's
            self._changed = True
        return self._verdict

    def _deadline_reason(self, missed: int, silent_s: float) -> Reason:
        rule = self.rule
        budget = (
            f"{missed} deadlines of {rule.period_s * 1e3:g} ms missed > miss_budget "
            f"{rule.miss_budget}; no frame for {silent_s:.3f} s of bus time"
        )
        if self._refused_since_good:
            kinds = ", ".join(f"{n} {k}" for k, n in sorted(self._refused_since_good.items()))
            return Reason(
                self.source,
                reasons.FRAMES_CORRUPT,
                self.kind.value,
                f"only refused frames since the last good one ({kinds}); {budget}",
            )
        if self._repeats_since_good:
            return Reason(
                self.source,
                reasons.COUNTER_STUCK,
                self.kind.value,
                f"{self._repeats_since_good} frames repeated counter {self._last_counter}; "
                f"{budget}",
            )
        return Reason(self.source, reasons.DEADLINE_MISSED, self.kind.value, budget)


class Supervisor:
    """Every supervised stream, and the bus time they are judged at (module docstring).

    :param rules: the streams and their rules.
    """

    def __init__(self, rules: Mapping[StreamKey, StreamRule]) -> None:
        self._streams = {
            key: StreamSupervisor(key[0], key[1].value if key[1] is not None else reasons.IMU, rule)
            for key, rule in rules.items()
        }
        #: The witnesses of each stream: the same message of the other senders.
        self._peers = {
            key: tuple(other for other in self._streams if other[0] is key[0] and other != key)
            for key in self._streams
        }
        #: The peers' counter clocks as they read at each stream's last good frame.
        self._marks: dict[StreamKey, dict[StreamKey, float]] = {}
        self._last_seq = -1
        self._reference_s: float | None = None
        self._verdicts: dict[StreamKey, StreamVerdict] = {
            key: StreamVerdict(StreamState.NODATA) for key in self._streams
        }
        #: Arrivals the handover no longer held when they were observed (a long stall).
        self.arrivals_lost = 0

    @classmethod
    def from_config(cls, cfg: RobotConfig) -> Supervisor:
        """Feedback and status of every board, and the IMU when ``firmware.imu_period_s`` is
        set, with the periods of ``firmware`` where ``supervision`` gives none."""
        sup, fw = cfg.supervision, cfg.firmware
        rules: dict[StreamKey, StreamRule] = {}
        for wheel in WHEEL_ORDER:
            rules[(StreamKind.FEEDBACK, wheel)] = StreamRule.from_config(
                sup.feedback, fw.feedback_period_s
            )
            rules[(StreamKind.STATUS, wheel)] = StreamRule.from_config(
                sup.status, fw.status_period_s
            )
        if fw.imu_period_s is not None:
            rules[(StreamKind.IMU, None)] = StreamRule.from_config(sup.imu, fw.imu_period_s)
        return cls(rules)

    @property
    def reference_s(self) -> float | None:
        """The bus time deadlines are judged at (None until some stream kept its rhythm)."""
        return self._reference_s

    def rule(self, key: StreamKey) -> StreamRule:
        """The rule of a stream.

        :raises KeyError: not supervised.
        """
        return self._streams[key].rule

    def observe(self, arrivals: Sequence[Arrival]) -> None:
        """Take the arrivals not seen yet (by ``seq``, ascending), then judge every stream."""
        reference = self._reference_s
        streams = self._streams
        # Only the tail is new: the handover is a window of the most recent ones.
        fresh = arrivals[-1].seq - self._last_seq if arrivals else 0
        if fresh <= 0:
            arrivals = ()
        elif fresh < len(arrivals):
            arrivals = arrivals[len(arrivals) - fresh :]
        for arrival in arrivals:
            if arrival.seq <= self._last_seq:
                continue
            if arrival.seq > self._last_seq + 1 and self._last_seq >= 0:
                self.arrivals_lost += arrival.seq - self._last_seq - 1
            self._last_seq = arrival.seq
            key = arrival.key
            stream = streams.get(key)
            if stream is None:
                continue
            before = stream.last_good_s, stream.clock_s
            mark = self._marks.get(key, {})
            if stream.arrive(arrival, mark) and (reference is None or arrival.stamp_s > reference):
                reference = arrival.stamp_s
            if (stream.last_good_s, stream.clock_s) != before:
                self._marks[key] = {peer: streams[peer].clock_s for peer in self._peers[key]}
        self._reference_s = reference
        for key, stream in streams.items():
            self._resolve(key, stream, reference)
        verdicts = self._verdicts
        for key, stream in streams.items():
            overdue = stream.overdue(reference)
            if overdue or stream.needs_judging:
                verdicts[key] = stream.judge(reference, self._witness_s(key) if overdue else None)

    def _progress_s(self, key: StreamKey, mark: Mapping[StreamKey, float]) -> float | None:
        """How far ``key``'s peers' counters advanced since ``mark`` (the :data:`WITNESSES`-th
        most advanced), s; None when it has fewer peers."""
        peers = self._peers[key]
        if len(peers) < WITNESSES:
            return None
        streams = self._streams
        progress = sorted((streams[p].clock_s - mark.get(p, 0.0) for p in peers), reverse=True)
        return progress[WITNESSES - 1]

    def _witness_s(self, key: StreamKey) -> float | None:
        mark = self._marks.get(key)
        return None if mark is None else self._progress_s(key, mark)

    def _resolve(self, key: StreamKey, stream: StreamSupervisor, reference: float | None) -> None:
        """Judge the counter steps the bus time did not explain, once the peers could show
        the same step: explained by them, or an error once a period of bus time has passed."""
        if not stream.pending:
            return
        rule = stream.rule
        waiting: list[_Step] = []
        for step in stream.pending:
            progress = self._progress_s(key, step.mark)
            slots = 0 if progress is None else round(progress / rule.period_s)
            if reference is not None and reference > step.arrival.stamp_s:
                # The peers' progress since then, as far as the bus time tells it, is not this
                # step's (on a bus that keeps its rhythm; one late for all senders adds none).
                slots -= round((reference - step.arrival.stamp_s) / rule.period_s)
            if step.delta <= slots + rule.max_counter_delta - 1:
                stream.resolve(step, error=False)
            elif reference is not None and reference >= step.arrival.stamp_s + rule.period_s:
                stream.resolve(step, error=True)
            else:
                waiting.append(step)
        # A bus without rhythm for a whole window (every sender late): the oldest steps get
        # the benefit of the doubt rather than pile up.
        while len(waiting) > rule.window_frames:
            stream.resolve(waiting.pop(0), error=False)
        stream.pending = waiting

    def verdict(self, kind: StreamKind, wheel: Wheel | None) -> StreamVerdict | None:
        """The latest verdict on a stream (None: not supervised)."""
        return self._verdicts.get((kind, wheel))

    def verdicts(self) -> Mapping[StreamKey, StreamVerdict]:
        """Every stream's latest verdict (a copy)."""
        return dict(self._verdicts)

    def problem(self, kind: StreamKind, wheel: Wheel | None) -> Reason | None:
        """Why a stream is not VALID (INIT: ``starting``), or None (VALID, NODATA, or not
        supervised: a stream never heard of is the absolute checks' business)."""
        verdict = self._verdicts.get((kind, wheel))
        return None if verdict is None else verdict.problem
