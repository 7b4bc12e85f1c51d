"""The validation layer on its own: every type it supports, every problem with its key path,
value, expectation and kind, and cross-field rules that run whatever failed elsewhere."""

from __future__ import annotations

import enum
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import pytest

from mecanum_drive.errors import ConfigError, ConfigIssue, IssueKind
from mecanum_drive.schema import Bounds, Problem, Rules, bounded, parse, spec


class Colour(enum.StrEnum):
    RED = "red"
    GREEN = "green"


@dataclass(frozen=True, slots=True)
class Inner:
    size_m: float = bounded(gt=0.0, le=2.0)
    count: int = bounded(3, ge=1, le=10)


@dataclass(frozen=True, slots=True)
class Outer:
    inner: Inner
    name: str = "outer"
    colour: Colour = Colour.RED
    mode: Literal["fast", "slow"] = "fast"
    enabled: bool = True
    limit: float | None = bounded(None, gt=0.0)
    tags: tuple[str, ...] = spec((), max_items=3, max_chars=4, distinct=True)
    key: int | str | None = spec(None, ge=-5, le=5, max_chars=3, blank_ok=True)
    side: Colour | Literal["both"] = Colour.RED


def issues(data: object, **kwargs: object) -> list[ConfigIssue]:
    result = parse(Outer, data, **kwargs)  # type: ignore[arg-type]
    assert result.value is None
    return list(result.issues)


def by_path(data: object) -> dict[str, ConfigIssue]:
    return {issue.path: issue for issue in issues(data)}


def test_schema_parses_every_supported_type() -> None:
    value = parse(
        Outer,
        {
            "inner": {"size_m": 1},
            "colour": "green",
            "mode": "slow",
            "enabled": False,
            "limit": 2,
            "tags": ["a", "b", "a"],
            "key": "x",
            "side": "both",
        },
    ).unwrap("t")
    assert value == Outer(
        Inner(1.0), "outer", Colour.GREEN, "slow", False, 2.0, ("a", "b"), "x", "both"
    )
    assert isinstance(value.inner.size_m, float)  # an int in the data, a float in the schema
    assert parse(Outer, {"inner": {"size_m": 1}, "key": -5, "side": "red"}).unwrap("t").key == -5


def test_schema_reports_every_problem_with_path_value_expectation_and_kind() -> None:
    found = by_path(
        {
            "inner": {"size_m": 3.0, "count": 1.5},
            "colour": "gren",
            "mode": 1,
            "enabled": "yes",
            "limit": math.nan,
            "tags": ["ok", 7, "toolong"],
            "key": 9,
        }
    )
    assert found["inner.size_m"] == ConfigIssue(
        "inner.size_m",
        "got 3.0, expected a number > 0 and <= 2",
        IssueKind.OUT_OF_RANGE,
        expected="a number > 0 and <= 2",
    )
    assert found["inner.size_m"].value == 3.0
    assert found["inner.count"].kind is IssueKind.WRONG_TYPE
    assert found["inner.count"].message == "got 1.5 (float), expected an integer >= 1 and <= 10"
    assert found["colour"].kind is IssueKind.INVALID_VALUE
    assert found["colour"].message.endswith("expected one of red, green; did you mean 'green'?")
    assert found["mode"].kind is IssueKind.WRONG_TYPE  # a number where a name belongs
    assert found["enabled"].message == "got 'yes' (str), expected true or false"
    assert found["limit"].kind is IssueKind.NOT_FINITE
    assert found["limit"].message == "got nan, expected a finite number (a number > 0 or null)"
    assert found["tags[1]"].kind is IssueKind.WRONG_TYPE
    assert found["tags[2]"].kind is IssueKind.OUT_OF_RANGE
    assert found["tags[2]"].message == "got a string of 7 characters, expected at most 4"
    assert found["key"].kind is IssueKind.OUT_OF_RANGE
    assert len(found) == 9


def test_schema_bool_is_never_a_number_and_infinities_are_refused() -> None:
    assert by_path({"inner": {"size_m": True}})["inner.size_m"].kind is IssueKind.WRONG_TYPE
    assert by_path({"inner": {"size_m": math.inf}})["inner.size_m"].kind is IssueKind.NOT_FINITE
    # An integer beyond any double (JSON allows it) is infinite, not an OverflowError.
    assert by_path({"inner": {"size_m": 10**400}})["inner.size_m"].kind is IssueKind.NOT_FINITE
    assert by_path({"inner": {"size_m": 1}, "key": True})["key"].kind is IssueKind.WRONG_TYPE


def test_schema_union_names_every_alternative() -> None:
    found = by_path({"inner": {"size_m": 1}, "key": 1.5, "side": "bth"})
    assert found["key"].message == (
        "got 1.5 (float), expected an integer >= -5 and <= 5, a string of at most 3 characters "
        "or null"
    )
    assert found["side"].message == (
        "got 'bth' (str), expected one of red, green, both; did you mean 'both'?"
    )


def test_schema_unknown_key_suggests_and_a_typo_is_not_also_missing() -> None:
    assert [str(i) for i in issues({"inner": {"size": 1}})] == [
        "inner.size: unknown key; did you mean 'size_m'? (allowed: size_m, count)"
    ]
    # A key that is no typo of a missing one leaves the missing key reported.
    assert [i.kind for i in issues({"inner": {"weight": 1}})] == [
        IssueKind.UNKNOWN_KEY,
        IssueKind.MISSING,
    ]


def test_schema_missing_and_not_a_mapping() -> None:
    assert [str(i) for i in issues(None)] == ["inner: missing required key (a mapping)"]
    assert [str(i) for i in issues([1])] == ["<top>: got [1] (list), expected a mapping of keys"]
    assert [str(i) for i in issues({"inner": 3})] == [
        "inner: got 3 (int), expected a mapping of keys"
    ]


def test_schema_tuple_item_count_and_wrong_type() -> None:
    found = by_path({"inner": {"size_m": 1}, "tags": ["a", "b", "c", "d"]})
    assert found["tags"].kind is IssueKind.OUT_OF_RANGE
    assert found["tags"].message == "got 4 items, expected 0 to 3 items"
    found = by_path({"inner": {"size_m": 1}, "tags": "a"})
    assert found["tags"].message == (
        "got 'a' (str), expected a list of 0 to 3 items, each a non-empty string of at most "
        "4 characters"
    )


def test_schema_given_shared_strict_and_null_as_absent() -> None:
    data = {"size_m": 1, "other": 1, "count": None}
    parsed = parse(Inner, data, shared=("other",), absent_if_null=True)
    assert parsed.unwrap("t") == Inner(1.0, 3)
    assert parse(Inner, {"other": 1}, given={"size_m": 0.5}, strict=False).unwrap("t").size_m == 0.5
    # A given field's key is not allowed in the data.
    (issue,) = parse(Inner, {"size_m": 1}, given={"size_m": 0.5}).issues
    assert issue.kind is IssueKind.UNKNOWN_KEY
    # Without absent_if_null, null is a value (here a wrong one).
    (issue,) = parse(Inner, {"size_m": None}).issues
    assert issue.message == "got None (NoneType), expected a number > 0 and <= 2"


@dataclass(frozen=True, slots=True)
class Limits:
    top: int = spec(check=lambda v, ctx: None if v <= ctx else Problem(f"above {ctx}"))
    rate: float = spec(default_from=float)  # the context's value
    each: tuple[int, ...] = spec(
        (),
        each=lambda v, ctx: None if v != 13 else Problem("unlucky", IssueKind.UNAVAILABLE),
    )


def test_schema_checks_and_defaults_from_the_context() -> None:
    assert parse(Limits, {"top": 3}, context=5).unwrap("t") == Limits(3, 5.0, ())
    found = {i.path: i for i in parse(Limits, {"top": 6, "each": [1, 13]}, context=5).issues}
    assert found["top"].message == "above 5"
    assert found["top"].kind is IssueKind.INVALID_VALUE
    assert found["each[1]"].kind is IssueKind.UNAVAILABLE


@dataclass(frozen=True, slots=True)
class Pair:
    low: float
    high: float
    label: str = "pair"


@dataclass(frozen=True, slots=True)
class Doc:
    first: Pair
    second: Pair
    title: str = "doc"


RULES = Rules()


@RULES.on(Pair)
def _ordered(low: float, high: float) -> Iterator[ConfigIssue]:
    if low > high:
        yield ConfigIssue(
            "low", f"got {low:g}, expected at most high ({high:g})", IssueKind.CONFLICT
        )


@RULES.on(Doc)
def _distinct(first: Pair, second: Pair) -> Iterator[ConfigIssue]:
    if first.label == second.label:
        yield ConfigIssue("second.label", "expected a label of its own", IssueKind.CONFLICT)


def test_schema_rules_run_on_what_parsed_whatever_failed_elsewhere() -> None:
    data = {
        "first": {"low": 2, "high": 1, "label": ""},  # a rule and a field fail here
        "second": {"low": 3, "high": 1},
        "titel": "x",
    }
    found = [str(i) for i in parse(Doc, data, rules=RULES).issues]
    assert found == [
        "titel: unknown key; did you mean 'title'? (allowed: first, second, title)",
        "first.label: got '' (str), expected a non-empty string",
        "first.low: got 2, expected at most high (1)",  # the label failed: the rule still ran
        "second.low: got 3, expected at most high (1)",
    ]
    # A broken rule leaves a value of the right types: the rules above it still read it.
    data = {"first": {"low": 2, "high": 1}, "second": {"low": 0, "high": 1}}
    found = [str(i) for i in parse(Doc, data, rules=RULES).issues]
    assert found == [
        "first.low: got 2, expected at most high (1)",
        "second.label: expected a label of its own",
    ]


def test_schema_rule_must_name_fields_of_its_class() -> None:
    with pytest.raises(TypeError, match="not fields of"):

        @Rules().on(Pair)
        def _bad(middle: float) -> Iterator[ConfigIssue]:
            yield from ()


def test_schema_unwrap_raises_a_config_error_naming_the_source() -> None:
    with pytest.raises(ConfigError) as info:
        parse(Inner, {}).unwrap("inner.yaml")
    assert str(info.value) == "inner.yaml: size_m: missing required key (a number > 0 and <= 2)"
    assert info.value.issues[0].kind is IssueKind.MISSING


def test_schema_bounds_describe_integers_exactly() -> None:
    limits = Bounds(ge=-(2**53), le=2**53).describe()
    assert limits == ">= -9007199254740992 and <= 9007199254740992"
    assert Bounds(gt=0.0, le=1.5).describe() == "> 0 and <= 1.5"


def test_config_issue_stays_constructible_as_before() -> None:
    issue = ConfigIssue("a.b", "bad")
    assert str(issue) == "a.b: bad"
    assert issue.kind is IssueKind.INVALID_VALUE
    assert str(ConfigIssue("", "cannot read")) == "cannot read"
    assert hash(ConfigIssue("x", "y", value=[1]))  # the bad value may be unhashable
