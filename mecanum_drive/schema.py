"""One validation layer: frozen dataclasses checked against untrusted data, every problem at once.

The schema *is* the dataclass: its fields, their types and defaults, and :func:`spec` metadata
(bounds, lengths, choices, checks).  :func:`parse` walks a dataclass over data loaded from YAML or
JSON, rejects unknown keys (with a "did you mean"), checks every value and collects *every*
problem as a :class:`~mecanum_drive.errors.ConfigIssue`: its key path (``geometry.wheel_radius_m``,
``events[1].ground_fraction``, ``topics[0]``), the bad value, what was expected and a
machine-readable :class:`~mecanum_drive.errors.IssueKind`.

Three readers stand on it: the robot configuration (:mod:`mecanum_drive.config`), scenario files
and the simulator's control requests (:mod:`mecanum_drive.sim.scenario`), and the socket API's
requests (:mod:`mecanum_drive.api.protocol`).  Standard library only (plus
:mod:`mecanum_drive.errors`), so the API client that shares the request schema stays light.

Field types: ``int`` and ``float`` (a bool is never a number; NaN and infinities are refused),
``str`` (non-empty unless ``blank_ok``), ``bool``, ``Literal[...]``, enums (by value), nested
dataclasses, ``tuple[X, ...]`` (from a list), ``X | None``, unions (of choices: one choice; of
other types: dispatched on the value's type) and ``object`` (anything, unchecked).

Cross-field rules are declared once, on the dataclass whose fields they read (:class:`Rules`):
a rule's parameters name those fields, and it runs whenever they parsed, however many *other*
fields failed.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import functools
import inspect
import math
import types
import typing
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

from mecanum_drive.errors import ConfigError, ConfigIssue, IssueKind

T = TypeVar("T")
R = TypeVar("R", bound=Callable[..., Iterable[ConfigIssue]])

#: Longest text of a bad value quoted in a message.
MAX_SHOWN_CHARS = 60

_META_KEY = "mecanum_drive.schema"


@dataclass(frozen=True, slots=True)
class Bounds:
    """Numeric bounds of one field (any of them may be None)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def describe(self) -> str:
        """The bounds as text, e.g. ``> 0 and <= 1`` (empty: unbounded)."""
        parts = [
            f"{op} {_number_text(limit)}"
            for op, limit in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le))
            if limit is not None
        ]
        return " and ".join(parts)

    def holds(self, value: float) -> bool:
        """Whether ``value`` lies within the bounds."""
        return not (
            (self.gt is not None and not value > self.gt)
            or (self.ge is not None and not value >= self.ge)
            or (self.lt is not None and not value < self.lt)
            or (self.le is not None and not value <= self.le)
        )


@dataclass(frozen=True, slots=True)
class Problem:
    """What a :data:`Check` found wrong with a value: the whole message, and its kind."""

    message: str
    kind: IssueKind = IssueKind.INVALID_VALUE


#: A condition that a field's type and bounds cannot state, e.g. one that depends on the
#: reader's context (the topics a server offers): ``(value, context) -> Problem | None``.
Check = Callable[[Any, Any], Problem | None]


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """What a field allows beyond its type (read from the field's metadata; see :func:`spec`)."""

    bounds: Bounds = Bounds()
    #: Longest string, characters.
    max_chars: int | None = None
    #: Whether an empty (or all-blank) string is allowed.
    blank_ok: bool = False
    #: Fewest and most items of a tuple (None: no limit).
    min_items: int = 0
    max_items: int | None = None
    #: Drop repeated items of a tuple (the first one stays).
    distinct: bool = False
    #: The allowed values of a ``str`` field known only at run time (a registry's names).
    choices: tuple[str, ...] | None = None
    #: Checked on the parsed value (on each item: ``each``), after its type and bounds.
    check: Check | None = None
    each: Check | None = None
    #: The default when the key is absent, from the parse's context.
    default_from: Callable[[Any], Any] | None = None


def spec(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    max_chars: int | None = None,
    blank_ok: bool = False,
    min_items: int = 0,
    max_items: int | None = None,
    distinct: bool = False,
    choices: Collection[str] | None = None,
    check: Check | None = None,
    each: Check | None = None,
    default_from: Callable[[Any], Any] | None = None,
) -> Any:
    """A dataclass field with schema metadata (and an optional default); see :class:`FieldSpec`.

    Bounds apply to a number, ``max_chars``/``blank_ok``/``choices`` to a string, and, for a
    tuple, to each of its items.
    """
    meta = {
        _META_KEY: FieldSpec(
            bounds=Bounds(gt=gt, ge=ge, lt=lt, le=le),
            max_chars=max_chars,
            blank_ok=blank_ok,
            min_items=min_items,
            max_items=max_items,
            distinct=distinct,
            choices=None if choices is None else tuple(choices),
            check=check,
            each=each,
            default_from=default_from,
        )
    }
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def field_spec(cls: type, name: str) -> FieldSpec:
    """The schema metadata of field ``name`` of dataclass ``cls`` (its bounds, limits ...).

    :raises KeyError: ``cls`` has no such field.
    """
    for fld in dataclasses.fields(cls):
        if fld.name == name:
            found: FieldSpec = fld.metadata.get(_META_KEY, FieldSpec())
            return found
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A dataclass field with numeric bounds (and an optional default)."""
    return spec(default, gt=gt, ge=ge, lt=lt, le=le)


class Rules:
    """Cross-field rules, by the dataclass whose fields they read.

    A rule is a function whose parameters are named after fields of that dataclass; it yields a
    :class:`ConfigIssue` per problem, its path relative to the dataclass (``rear_right.node_id``
    from a rule on the wheels).  It runs wherever that dataclass is parsed, as soon as the
    fields it names parsed, even when others failed::

        RULES = Rules()

        @RULES.on(RobotConfig)
        def _timeouts(control: ControlConfig, health: HealthConfig) -> Iterator[ConfigIssue]:
            ...
    """

    def __init__(self) -> None:
        self._rules: dict[type, list[tuple[Callable[..., Iterable[ConfigIssue]], tuple[str, ...]]]]
        self._rules = {}

    def on(self, cls: type) -> Callable[[R], R]:
        """Register the decorated function as a rule on ``cls``.

        :raises TypeError: a parameter names no field of ``cls`` (a schema bug).
        """

        def register(rule: R) -> R:
            names = tuple(inspect.signature(rule).parameters)
            fields = {f.name for f in dataclasses.fields(cls)}
            unknown = [name for name in names if name not in fields]
            if unknown:
                raise TypeError(f"rule {rule.__name__} reads {unknown}, not fields of {cls}")
            self._rules.setdefault(cls, []).append((rule, names))
            return rule

        return register

    def of(
        self, cls: type
    ) -> tuple[tuple[Callable[..., Iterable[ConfigIssue]], tuple[str, ...]], ...]:
        """The rules on ``cls`` with the fields each reads, in the order they were declared."""
        return tuple(self._rules.get(cls, ()))


@dataclass(frozen=True, slots=True)
class Parsed(Generic[T]):
    """The outcome of :func:`parse`: the value (None when anything is wrong) and every issue."""

    value: T | None
    issues: tuple[ConfigIssue, ...]

    def unwrap(self, source: str) -> T:
        """The value.

        :raises ConfigError: listing every issue, from ``source`` (a file name).
        """
        if self.issues or self.value is None:
            raise ConfigError(self.issues, source)
        return self.value


def parse(
    cls: type[T],
    data: object,
    *,
    path: str = "",
    context: object = None,
    given: Mapping[str, Any] | None = None,
    shared: Collection[str] = (),
    strict: bool = True,
    absent_if_null: bool = False,
    rules: Rules | None = None,
) -> Parsed[T]:
    """Validate ``data`` (a mapping, or None for an empty one) into a ``cls``.

    :param path: key path of ``data`` within its document, prefixed to every issue's path.
    :param context: passed to the fields' checks and ``default_from`` (e.g. what a server offers).
    :param given: values of fields that do not come from ``data`` (their keys are not allowed).
    :param shared: keys of ``data`` that another schema reads: allowed, not read.
    :param strict: report keys that are neither fields nor ``shared`` (False: ignore them).
    :param absent_if_null: a null value counts as an absent key (JSON APIs), instead of being a
        value in itself (YAML's ``null`` turns an optional limit off).
    :param rules: the cross-field rules to run (on ``cls`` and on nested dataclasses).
    """
    walker = _Walker(context, absent_if_null, rules)
    shared = shared if isinstance(shared, tuple) else tuple(shared)
    value = walker.dataclass(cls, data, path, given or {}, shared, strict)
    issues = tuple(walker.issues)
    return Parsed(None if issues or value is _FAILED else value, issues)


def describe(value: object) -> str:
    """A bad value for a message: its repr (shortened) and its type, ``'fast' (str)``."""
    return f"{_shorten(repr(value))} ({type(value).__name__})"


def suggest(word: str, allowed: Collection[str]) -> str | None:
    """The allowed word a typo most likely meant: a close match, or the only one the word is a
    prefix of (``jerk`` -> ``jerk_radps3``: the unit suffix was forgotten)."""
    close = difflib.get_close_matches(word, list(allowed), n=1)
    if close:
        return close[0]
    prefixed = [a for a in allowed if a.startswith(word + "_")]
    return prefixed[0] if len(prefixed) == 1 else None


def expected_text(tp: Any, field_spec: FieldSpec | None = None) -> str:
    """What a value of type ``tp`` must be, in words: ``a number > 0 and <= 1 or null``."""
    fs = field_spec or FieldSpec()
    if _is_union(tp):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        nullable = len(members) < len(typing.get_args(tp))
        options = _union_options(members, fs)
        if options is not None:
            texts = ["one of " + ", ".join(_option_text(o) for o in options)]
        else:
            texts = [expected_text(m, fs) for m in members]
        texts += ["null"] if nullable else []
        return texts[0] if len(texts) == 1 else ", ".join(texts[:-1]) + " or " + texts[-1]
    options = _options(tp, fs)
    if options is not None:
        return "one of " + ", ".join(_option_text(o) for o in options)
    if tp is object or tp is Any:
        return "any value"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        count = _count_text(fs)
        text = "a list" + (f" of {count}" if count else "")
        return text if item is object else f"{text}, each {expected_text(item, fs)}"
    if tp is bool:
        return "true or false"
    if tp is str:
        text = "a string" if fs.blank_ok else "a non-empty string"
        return text + (f" of at most {fs.max_chars} characters" if fs.max_chars else "")
    rng = fs.bounds.describe()
    base = "an integer" if tp is int else "a number"
    return f"{base} {rng}" if rng else base


# --------------------------------------------------------------------------------------------
# The walker
# --------------------------------------------------------------------------------------------
#
# Each field's type is resolved once into a _Plan (the socket API parses every request), and
# the words of what was expected are only written for a value that fails.

_NUMBER_TYPES = (int, float)
#: "No value": the field failed (its issue is recorded) or is absent.
_FAILED: Any = object()
_REQUIRED: Any = object()
_NONE: frozenset[str] = frozenset()


class _Shape(enum.Enum):
    UNION = enum.auto()
    CHOICE = enum.auto()
    ANY = enum.auto()
    DATACLASS = enum.auto()
    TUPLE = enum.auto()
    BOOL = enum.auto()
    STR = enum.auto()
    INT = enum.auto()
    FLOAT = enum.auto()


@dataclass(frozen=True, slots=True)
class _Plan:
    """How to read a value of one type (``shown``: the declared type, for the messages)."""

    shape: _Shape
    tp: Any
    shown: Any
    spec: FieldSpec
    nullable: bool = False
    #: CHOICE: the allowed values (Literal members, enum members, choices) and their types.
    options: tuple[Any, ...] = ()
    option_types: frozenset[type] = frozenset()
    #: CHOICE: (type, value) -> option (every option's value is hashable: str, int, bool).
    lookup: Mapping[tuple[type, Any], Any] = dataclasses.field(default_factory=dict)
    #: UNION: one plan per member but None; TUPLE: the plan of its items.
    members: tuple[_Plan, ...] = ()
    item: _Plan | None = None

    def expected(self) -> str:
        return expected_text(self.shown, self.spec)


def _plan(tp: Any, fs: FieldSpec, shown: Any = None) -> _Plan:
    shown = tp if shown is None else shown
    if _is_union(tp):
        args = typing.get_args(tp)
        members = [a for a in args if a is not type(None)]
        nullable = len(members) < len(args)
        options = _union_options(members, fs)
        if options is not None:
            return _choice_plan(tp, shown, fs, options, nullable)
        plans = tuple(_plan(m, fs, tp) for m in members)
        return _Plan(_Shape.UNION, tp, shown, fs, nullable=nullable, members=plans)
    options = _options(tp, fs)
    if options is not None:
        return _choice_plan(tp, shown, fs, options, False)
    if tp is object or tp is Any:
        return _Plan(_Shape.ANY, tp, shown, fs)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _Plan(_Shape.DATACLASS, tp, shown, fs)
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) != 2 or args[1] is not Ellipsis:
            raise TypeError(f"unsupported schema type {tp!r}: use tuple[X, ...]")
        return _Plan(_Shape.TUPLE, tp, shown, fs, item=_plan(args[0], fs))
    simple = {bool: _Shape.BOOL, str: _Shape.STR, int: _Shape.INT, float: _Shape.FLOAT}
    if tp in simple:
        return _Plan(simple[tp], tp, shown, fs)
    raise TypeError(f"unsupported schema type {tp!r}")  # a schema bug, not user input


def _choice_plan(
    tp: Any, shown: Any, fs: FieldSpec, options: tuple[Any, ...], nullable: bool
) -> _Plan:
    # type() in the key too: True is not the Literal 1, nor 1 the string '1'.
    lookup = {(type(_option_value(o)), _option_value(o)): o for o in options}
    return _Plan(
        _Shape.CHOICE,
        tp,
        shown,
        fs,
        nullable=nullable,
        options=options,
        option_types=frozenset(t for t, _ in lookup),
        lookup=lookup,
    )


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    plan: _Plan
    default: Any  # _REQUIRED when the field has none
    factory: Callable[[], Any] | None


@functools.cache
def _fields(cls: type) -> tuple[_Field, ...]:
    """The fields of a schema dataclass, resolved once."""
    hints = typing.get_type_hints(cls)
    out = []
    for fld in dataclasses.fields(cls):
        factory = None if fld.default_factory is dataclasses.MISSING else fld.default_factory
        default = _REQUIRED if fld.default is dataclasses.MISSING else fld.default
        plan = _plan(hints[fld.name], fld.metadata.get(_META_KEY, FieldSpec()))
        out.append(_Field(fld.name, plan, default, factory))
    return tuple(out)


@functools.cache
def _layout(
    cls: type, given: frozenset[str], shared: tuple[str, ...]
) -> tuple[tuple[_Field, ...], tuple[str, ...], frozenset[str]]:
    """The fields read from the data, and the keys allowed (in order, and as a set)."""
    fields = tuple(f for f in _fields(cls) if f.name not in given)
    allowed = tuple(dict.fromkeys([*shared, *(f.name for f in fields)]))
    return fields, allowed, frozenset(allowed)


class _Walker:
    """Walks one parse, collecting issues in the order found."""

    def __init__(self, context: object, absent_if_null: bool, rules: Rules | None) -> None:
        self.context = context
        self.absent_if_null = absent_if_null
        self.rules = rules
        self.issues: list[ConfigIssue] = []

    def fail(self, path: str, kind: IssueKind, message: str, value: object, expected: str) -> Any:
        self.issues.append(ConfigIssue(path or "<top>", message, kind, value, expected))
        return _FAILED

    def dataclass(
        self,
        cls: type,
        raw: object,
        path: str,
        given: Mapping[str, Any],
        shared: tuple[str, ...],
        strict: bool,
    ) -> Any:
        if raw is None:
            raw = {}
        if not isinstance(raw, dict) and not isinstance(raw, Mapping):  # dict: the fast path
            expected = "a mapping of keys"
            return self.fail(
                path,
                IssueKind.WRONG_TYPE,
                f"got {describe(raw)}, expected {expected}",
                raw,
                expected,
            )
        fields, allowed, allowed_set = _layout(cls, frozenset(given) if given else _NONE, shared)
        # A typo of a required key is reported once, as the typo, not again as a missing key.
        typo_of: set[str] = set()
        if strict:
            for key in raw:
                if isinstance(key, str) and key in allowed_set:
                    continue
                close = suggest(str(key), allowed)
                hint = f"; did you mean {close!r}?" if close else ""
                self.fail(
                    _join(path, str(key)),
                    IssueKind.UNKNOWN_KEY,
                    f"unknown key{hint} (allowed: {', '.join(allowed)})",
                    key,
                    "one of " + ", ".join(allowed),
                )
                if close is not None and close not in raw:
                    typo_of.add(close)
        values: dict[str, Any] = dict(given)
        complete = True
        for fld in fields:
            raw_value = raw.get(fld.name, _FAILED)
            if raw_value is not _FAILED and not (self.absent_if_null and raw_value is None):
                sub = f"{path}.{fld.name}" if path else fld.name
                value = self.value(fld.plan, raw_value, sub)
                check = fld.plan.spec.check
                if value is not _FAILED and check is not None:
                    value = self.checked(check, value, raw_value, sub, fld.plan)
            elif fld.plan.spec.default_from is not None:
                value = fld.plan.spec.default_from(self.context)
            elif fld.factory is not None:
                value = fld.factory()
            elif fld.default is not _REQUIRED:
                value = fld.default
            elif fld.name in typo_of:
                value = _FAILED
            else:
                expected = fld.plan.expected()
                value = self.fail(
                    _join(path, fld.name),
                    IssueKind.MISSING,
                    f"missing required key ({expected})",
                    None,
                    expected,
                )
            if value is _FAILED:
                complete = False
            else:
                values[fld.name] = value
        for rule, names in self.rules.of(cls) if self.rules is not None else ():
            if all(name in values for name in names):
                for issue in rule(**{name: values[name] for name in names}):
                    self.issues.append(dataclasses.replace(issue, path=_join(path, issue.path)))
        # A broken rule leaves a value of the right types: rules on the enclosing dataclass can
        # still read it (parse() returns no value while any issue stands).
        return cls(**values) if complete else _FAILED

    def checked(self, check: Check, value: Any, raw: object, path: str, plan: _Plan) -> Any:
        problem = check(value, self.context)
        if problem is None:
            return value
        return self.fail(path, problem.kind, problem.message, raw, plan.expected())

    def value(self, plan: _Plan, raw: object, path: str) -> Any:
        shape = plan.shape
        if shape is _Shape.FLOAT or shape is _Shape.INT:
            return self.number(plan, raw, path)
        if raw is None and plan.nullable:
            return None
        if shape is _Shape.CHOICE:
            return self.choice(plan, raw, path)
        if shape is _Shape.STR:
            return self.string(plan, raw, path)
        if shape is _Shape.BOOL:
            return raw if isinstance(raw, bool) else self.wrong_type(plan, raw, path)
        if shape is _Shape.DATACLASS:
            return self.dataclass(plan.tp, raw, path, {}, (), True)
        if shape is _Shape.TUPLE:
            return self.sequence(plan, raw, path)
        if shape is _Shape.UNION:
            for member in plan.members:
                if _accepts(member, raw):
                    return self.value(member, raw, path)
            return self.wrong_type(plan, raw, path)
        return raw  # _Shape.ANY

    def wrong_type(self, plan: _Plan, raw: object, path: str) -> Any:
        expected = plan.expected()
        return self.fail(
            path, IssueKind.WRONG_TYPE, f"got {describe(raw)}, expected {expected}", raw, expected
        )

    def choice(self, plan: _Plan, raw: object, path: str) -> Any:
        if type(raw) not in plan.option_types:
            return self.wrong_type(plan, raw, path)
        option = plan.lookup.get((type(raw), raw), _FAILED)
        if option is not _FAILED:
            return option
        close = None
        if isinstance(raw, str):
            close = suggest(raw, [_option_text(o) for o in plan.options])
        hint = f"; did you mean {close!r}?" if close else ""
        expected = plan.expected()
        return self.fail(
            path,
            IssueKind.INVALID_VALUE,
            f"got {describe(raw)}, expected {expected}{hint}",
            raw,
            expected,
        )

    def sequence(self, plan: _Plan, raw: object, path: str) -> Any:
        fs, item = plan.spec, plan.item
        assert item is not None  # a TUPLE plan has one
        if not isinstance(raw, list | tuple):
            return self.wrong_type(plan, raw, path)
        if len(raw) < fs.min_items or (fs.max_items is not None and len(raw) > fs.max_items):
            return self.fail(
                path,
                IssueKind.OUT_OF_RANGE,
                f"got {len(raw)} item{'s' if len(raw) != 1 else ''}, expected {_count_text(fs)}",
                raw,
                plan.expected(),
            )
        items = []
        complete = True
        for index, raw_item in enumerate(raw):
            sub = f"{path}[{index}]"
            value = self.value(item, raw_item, sub)
            if value is not _FAILED and fs.each is not None:
                value = self.checked(fs.each, value, raw_item, sub, item)
            if value is _FAILED:
                complete = False
            else:
                items.append(value)
        if not complete:
            return _FAILED
        return tuple(dict.fromkeys(items)) if fs.distinct else tuple(items)

    def string(self, plan: _Plan, raw: object, path: str) -> Any:
        fs = plan.spec
        if not isinstance(raw, str):
            return self.wrong_type(plan, raw, path)
        if not fs.blank_ok and not raw.strip():
            expected = plan.expected()
            return self.fail(
                path,
                IssueKind.INVALID_VALUE,
                f"got {describe(raw)}, expected {expected}",
                raw,
                expected,
            )
        if fs.max_chars is not None and len(raw) > fs.max_chars:
            return self.fail(
                path,
                IssueKind.OUT_OF_RANGE,
                f"got a string of {len(raw)} characters, expected at most {fs.max_chars}",
                raw,
                plan.expected(),
            )
        return raw

    def number(self, plan: _Plan, raw: object, path: str) -> Any:
        if isinstance(raw, bool) or not isinstance(raw, _NUMBER_TYPES):
            return self.wrong_type(plan, raw, path)
        value: float = raw
        if plan.shape is _Shape.INT:
            if not isinstance(raw, int):
                return self.wrong_type(plan, raw, path)
        else:
            try:
                value = float(raw)
            except OverflowError:  # an integer beyond any double (JSON allows it)
                value = math.inf if raw > 0 else -math.inf
            if not math.isfinite(value):
                expected = plan.expected()
                return self.fail(
                    path,
                    IssueKind.NOT_FINITE,
                    f"got {value!r}, expected a finite number ({expected})",
                    raw,
                    expected,
                )
        if not plan.spec.bounds.holds(value):
            expected = plan.expected()
            shown_raw = _shorten(repr(raw))  # the type is right, only the value is off
            return self.fail(
                path, IssueKind.OUT_OF_RANGE, f"got {shown_raw}, expected {expected}", raw, expected
            )
        return value


def _shorten(text: str) -> str:
    return text if len(text) <= MAX_SHOWN_CHARS else text[: MAX_SHOWN_CHARS - 3] + "..."


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _options(tp: Any, fs: FieldSpec) -> tuple[Any, ...] | None:
    """The values a choice type allows (a Literal's, an enum's members, a ``str`` field's
    ``choices``), or None when ``tp`` is not a choice."""
    if typing.get_origin(tp) is Literal:
        return typing.get_args(tp)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tuple(tp)
    if tp is str and fs.choices is not None:
        return fs.choices
    return None


def _union_options(members: list[Any], fs: FieldSpec) -> tuple[Any, ...] | None:
    """A union of choices is one choice (``Wheel | Literal["all"]``); otherwise None."""
    per_member = [_options(m, fs) for m in members]
    if not members or any(o is None for o in per_member):
        return None
    return tuple(option for options in per_member for option in options or ())


def _option_value(option: Any) -> Any:
    return option.value if isinstance(option, enum.Enum) else option


def _option_text(option: Any) -> str:
    return str(_option_value(option))


def _accepts(plan: _Plan, raw: object) -> bool:
    """Whether a union member is the one meant for a value of this type."""
    shape = plan.shape
    if shape is _Shape.INT:
        return isinstance(raw, int) and not isinstance(raw, bool)
    if shape is _Shape.FLOAT:
        return isinstance(raw, int | float) and not isinstance(raw, bool)
    if shape is _Shape.BOOL:
        return isinstance(raw, bool)
    if shape is _Shape.STR:
        return isinstance(raw, str)
    if shape is _Shape.DATACLASS:
        return isinstance(raw, Mapping)
    if shape is _Shape.TUPLE:
        return isinstance(raw, list | tuple)
    if shape is _Shape.CHOICE:
        return type(raw) in plan.option_types
    return True  # _Shape.ANY (a UNION member is never a union)


def _count_text(fs: FieldSpec) -> str:
    low, high = fs.min_items, fs.max_items
    if high is not None:
        return f"{low} to {high} items" if low != high else f"{low} item{'s' if low != 1 else ''}"
    return f"at least {low} item{'s' if low != 1 else ''}" if low else ""


def _number_text(limit: float) -> str:
    """A bound as written: integers exactly (2^53, not 9.0072e+15), other numbers by ``:g``."""
    return str(limit) if isinstance(limit, int) else f"{limit:g}"
