"""A bounded run of the API fuzzer (tools/fuzz_api.py) with a fixed seed, and proof that its
reply checks fail on a wrong id, a wrong outcome or an internal error."""

from __future__ import annotations

import argparse
from collections import Counter

import pytest

from tools import fuzz_api
from tools.fuzz_api import Packet, _judge
from tools.fuzz_checks import Checker

pytestmark = pytest.mark.integration


def test_fuzz_api_holds_every_invariant() -> None:
    doc = fuzz_api.fuzz(argparse.Namespace(seed=1, messages=1500, clients=3))
    assert doc["violations"] == {"total": 0, "by_kind": {}, "first": []}
    replies = doc["replies_by_outcome"]
    assert isinstance(replies, dict)
    # Served, refused for each class of problem, and arbitrated between the clients.
    for outcome in ("ok", "malformed", "oversized", "not_finite", "wrong_type", "busy"):
        assert replies.get(outcome, 0) > 0, outcome
    assert doc["commands_checked"] > 0


def _reply(request_id: object, code: str | None = None) -> dict[str, object]:
    if code is None:
        return {"type": "reply", "id": request_id, "ok": True, "result": {}}
    return {"type": "reply", "id": request_id, "ok": False, "error": {"code": code}}


def test_judge_flags_a_reply_without_the_request_id() -> None:
    checker, sent = Checker(20.0), Counter[str]()
    packet = Packet(b"{}", frozenset({"out_of_range"}), "invalid:setpoint_limit", 41)
    _judge(checker, packet, _reply(None, "out_of_range"), sent, 0)
    assert checker.counts == {"reply_id": 1}


def test_judge_flags_a_wrong_outcome_an_internal_error_and_no_reply() -> None:
    checker, sent = Checker(20.0), Counter[str]()
    packet = Packet(b"{}", frozenset({"wrong_type"}), "invalid:wrong_type_str", 3)
    _judge(checker, packet, _reply(3), sent, 0)
    _judge(checker, packet, _reply(3, "internal"), sent, 1)
    _judge(checker, packet, None, sent, 2)
    assert checker.counts == {"wrong_outcome": 1, "internal_error": 1, "no_reply": 1}
    assert sent == {"ok": 1, "internal": 1}
