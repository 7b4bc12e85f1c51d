"""The deadman of the jog tool: motion holds only while keys keep arriving (pure, explicit time).

A terminal cannot report a key release; it sends a held key once, waits its *repeat delay*
(typically 0.5-0.66 s; ``xset q`` shows it) and then repeats it every *repeat interval*
(typically 30-40 ms).  teleop_twist_keyboard's complaints come from getting this wrong: no
timeout keeps the robot going after release; a timeout shorter than the repeat delay stutters.

So there are two timeouts:

* after a *new* key (a different key, or the same one after the hold lapsed): ``initial_s``,
  longer than the repeat delay, so the gap before the first repeat never stops the robot;
* once the same key arrives again within the timeout it is *repeating*: ``repeat_s``, longer
  than the repeat interval plus jitter (SSH), so a release stops the robot soon.

A single tap therefore moves the robot for ``initial_s``; a release after holding stops it
``repeat_s`` after the last repeat.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class DeadmanView:
    """The deadman at one instant.

    :param key: the key being held (None: nothing held).
    :param repeating: True once the key has repeated.
    :param remaining_s: seconds until the hold lapses (0 when nothing is held).
    """

    key: str | None
    repeating: bool
    remaining_s: float


class Deadman:
    """Tracks the held key and when its hold lapses.

    :param initial_s: timeout after a new key, s (longer than the terminal's repeat delay).
    :param repeat_s: timeout while the key repeats, s (longer than the repeat interval).
    :raises ValueError: a timeout that is not positive, or ``repeat_s > initial_s``.
    """

    __slots__ = ("_initial_s", "_key", "_last_s", "_repeat_s", "_repeating")

    def __init__(self, initial_s: float, repeat_s: float) -> None:
        if not (initial_s > 0.0 and repeat_s > 0.0):
            raise ValueError(f"timeouts must be > 0, got {initial_s!r} and {repeat_s!r}")
        if repeat_s > initial_s:
            raise ValueError(f"repeat_s ({repeat_s:g}) must not exceed initial_s ({initial_s:g})")
        self._initial_s = initial_s
        self._repeat_s = repeat_s
        self._key: str | None = None
        self._last_s = 0.0
        self._repeating = False

    @property
    def initial_s(self) -> float:
        """The timeout after a new key, s."""
        return self._initial_s

    @property
    def repeat_s(self) -> float:
        """The timeout while a key repeats, s."""
        return self._repeat_s

    def _timeout_s(self) -> float:
        return self._repeat_s if self._repeating else self._initial_s

    def held(self, now_s: float) -> bool:
        """True while the last key's hold has not lapsed at ``now_s``."""
        return self._key is not None and now_s - self._last_s <= self._timeout_s()

    def press(self, key: str, now_s: float) -> None:
        """A motion key arrived at ``now_s``."""
        self._repeating = key == self._key and self.held(now_s)
        self._key = key
        self._last_s = now_s

    def release(self) -> None:
        """Drop the hold at once (a stop key, an e-stop, quitting)."""
        self._key = None
        self._repeating = False

    def expires_s(self) -> float | None:
        """When the current hold lapses (None: nothing held)."""
        if self._key is None:
            return None
        return self._last_s + self._timeout_s()

    def view(self, now_s: float) -> DeadmanView:
        """The deadman at ``now_s`` (for the screen)."""
        if not self.held(now_s):
            return DeadmanView(None, False, 0.0)
        return DeadmanView(self._key, self._repeating, self._last_s + self._timeout_s() - now_s)
