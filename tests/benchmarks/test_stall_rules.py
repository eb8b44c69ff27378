"""``benchmarks/stall_rules.py``: a rule's stop replayed on a recorded trace is where the optimiser stops."""

from __future__ import annotations

import json

import pytest

from benchmarks import stall_rules


def variant(values: list[float], stalled: bool) -> list[dict]:
    """One optimisation of a planning record's variant: its J at every evaluation."""
    return [{"values": values, "stalled": stalled, "settings": {}}]


def record(old: list[float], new: list[float], stalled: bool = False) -> dict:
    """A planning record with today's search (``old``) and another (``new``)."""
    return {
        "commit": "abc",
        "trial": 7,
        "H": 60,
        "variants": {"old": variant(old, False), "new": variant(new, stalled)},
    }


def test_replay_gives_each_rule_its_stop_and_whether_it_reaches_the_reference():
    new = [-1.0, -5.0, -9.0, -10.0, -10.005, -10.006, -10.5]
    out = stall_rules.replay(new, reference=-10.001, rules=[(2, 1e-3), (2, 1e-5)])
    assert out["evaluations_to_reference"] == 5
    first, second = out["rules"]
    assert (first["evaluations"], first["best_J"], first["reaches_reference"]) == (6, -10.006, True)
    assert (second["evaluations"], second["best_J"]) == (7, -10.5)  # never fires: the whole trace


def test_a_stalled_variant_is_not_a_whole_trace(tmp_path):
    path = tmp_path / "planning.json"
    path.write_text(json.dumps([record([-1.0, -2.0], [-1.0, -3.0], stalled=True)]))
    out = tmp_path / "rules.json"
    assert stall_rules.main([str(path), "--out", str(out), "--allow-dirty"]) == 0
    assert json.loads(out.read_text())["traces"] == []


def test_the_reference_is_the_best_of_the_old_search(tmp_path):
    path = tmp_path / "planning.json"
    path.write_text(json.dumps([record([-1.0, -2.0, float("nan"), -1.5], [-1.0, -3.0, -3.0, -3.0])]))
    out = tmp_path / "rules.json"
    stall_rules.main([str(path), "--out", str(out), "--allow-dirty"])
    (trace,) = json.loads(out.read_text())["traces"]
    assert trace["reference_J"] == pytest.approx(-2.0)
    assert trace["evaluations_to_reference"] == 2
