"""The summary JSON: one compact row per run, aggregates per configuration, the weak-baseline reference per
MDP, and the data-efficiency ratio (env steps to the first full flight, PILCO vs the best of SAC and PPO).

A configuration is an algorithm (``pilco-linear``) or, for runs with a label (``pilco_learn.py --label``), the
algorithm and its label (``pilco-linear/defaults``); the data-efficiency ratio compares unlabelled runs only,
the suite's own protocol."""

from __future__ import annotations

import datetime as _dt
import statistics
from collections import Counter, defaultdict
from collections.abc import Sequence
from typing import Any

from benchmarks.suite.config import DT_S
from benchmarks.suite.records import SUMMARY_SCHEMA

_EVAL_KEYS = (
    "return_mean",
    "return_std",
    "length_mean",
    "length_std",
    "flight_time_mean_s",
    "survival",
    "env_steps",
    "n_flights",
)
RL_FAMILIES = ("sac", "ppo")
#: Statuses whose numbers count: finished runs, and runs killed after a checkpoint (their last one stands in).
USABLE = ("ok", "partial")


def _eval_view(point: dict[str, Any] | None) -> dict[str, Any] | None:
    if point is None:
        return None
    return {k: point[k] for k in _EVAL_KEYS if k in point}


def config_name(algo: str, label: str | None) -> str:
    """The configuration of a run: its algorithm, and ``/label`` when it has one."""
    return f"{algo}/{label}" if label else algo


def compact_run(record: dict[str, Any]) -> dict[str, Any]:
    """The summary row of one run record."""
    first = record.get("first_success")
    return {
        "run_id": record["run_id"],
        "algo": record["algo"],
        "label": record.get("label") or "",
        "config": config_name(record["algo"], record.get("label")),
        "task": (record.get("task") or {}).get("name", f"mdp{record['mdp']}"),
        "family": record["family"],
        "mdp": record["mdp"],
        "seed": record["seed"],
        "status": record["status"],
        "error": (record.get("error") or "").strip().splitlines()[-1:] or None,
        "budget_steps": record["budget_steps"],
        "total": record.get("total"),
        "stopped_because": record.get("stopped_because"),
        "max_wall_s": record["spec"].get("max_wall_s"),
        "load_avg_1m": (record.get("machine") or {}).get("load_avg_1m"),
        "first_success": None
        if first is None
        else {
            "episodes": first["episode"],
            "trials": first["trial"] if first.get("trial") is not None else first["episode"],
            "env_steps": first["env_steps"],
            "experience_s": first["env_steps"] * DT_S,
            "wall_s": first["wall_s"],
        },
        "longest_training_flight": record.get("longest_training_flight"),
        "best_eval": _eval_view(record.get("best_eval")),
        "final_eval": _eval_view(record.get("final_eval")),
        "model_path": record.get("model_path"),
    }


def _stats(values: Sequence[float | None]) -> dict[str, float] | None:
    """Median, min, max and count of the known values (a converted ``pilco_learn/run/v1`` record does not
    know its episodes: ``None``)."""
    values = [v for v in values if v is not None]
    if not values:
        return None
    return {
        "median": float(statistics.median(values)),
        "min": float(min(values)),
        "max": float(max(values)),
        "n": len(values),
    }


def group_stats(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Aggregates of the rows of one algorithm (successful-run statistics only over runs that succeeded)."""
    ok = [r for r in rows if r["status"] in USABLE]
    succ = [r for r in ok if r["first_success"] is not None]
    best = [r["best_eval"]["return_mean"] for r in ok if r["best_eval"]]
    final = [r["final_eval"]["return_mean"] for r in ok if r["final_eval"]]
    return {
        "n_runs": len(rows),
        "n_ok": len(ok),
        "mdps": sorted({r["mdp"] for r in rows}),
        "budget_steps": sorted({r["budget_steps"] for r in rows}),
        "env_steps_done": _stats([r["total"]["env_steps"] for r in ok]),
        "stopped_because": dict(Counter(r["stopped_because"] for r in ok)),
        "n_success": len(succ),
        "success_mdps": sorted({r["mdp"] for r in succ}),
        "trials_to_success": _stats([r["first_success"]["trials"] for r in succ]),
        "episodes_to_success": _stats([r["first_success"]["episodes"] for r in succ]),
        "steps_to_success": _stats([r["first_success"]["env_steps"] for r in succ]),
        "wall_to_success_s": _stats([r["first_success"]["wall_s"] for r in succ]),
        "best_return": _stats(best),
        "final_return": _stats(final),
        "final_survival": _stats([r["final_eval"]["survival"] for r in ok if r["final_eval"]]),
    }


def _steps_to_success(rows: Sequence[dict[str, Any]], mdps: set[int] | None) -> list[int]:
    return [
        r["first_success"]["env_steps"]
        for r in rows
        if r["first_success"] is not None and (mdps is None or r["mdp"] in mdps)
    ]


def data_efficiency_ratio(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Env steps to the first full-length flight: the best SAC/PPO run over PILCO's median.

    Compared on the MDPs both sides ran. When no SAC/PPO run flew a full flight, the ratio is a lower bound
    (their largest budget over PILCO's median); when PILCO never did, there is no ratio.
    """
    own = [r for r in rows if not r.get("label") and r["status"] in USABLE]
    pilco = [r for r in own if r["family"] == "pilco"]
    rl = [r for r in own if r["family"] in RL_FAMILIES]
    common = {r["mdp"] for r in pilco} & {r["mdp"] for r in rl}
    result: dict[str, Any] = {
        "mdps": sorted(common),
        "pilco_median_steps": None,
        "rl_best_steps": None,
        "rl_best_algo": None,
        "ratio": None,
        "kind": None,
    }
    if not common:
        result["kind"] = "not run"
        return result
    pilco_steps = _steps_to_success(pilco, common)
    if not pilco_steps:
        result["kind"] = "PILCO flew no full flight"
        return result
    median = float(statistics.median(pilco_steps))
    result["pilco_median_steps"] = median
    rl_hits = [
        (r["first_success"]["env_steps"], r["algo"])
        for r in rl
        if r["first_success"] is not None and r["mdp"] in common
    ]
    if rl_hits:
        steps, algo = min(rl_hits)
        result.update(rl_best_steps=steps, rl_best_algo=algo, ratio=steps / median, kind="exact")
    else:
        budget = max(r["total"]["env_steps"] for r in rl if r["mdp"] in common)
        result.update(rl_best_steps=None, ratio=budget / median, kind="lower bound", rl_largest_budget=budget)
    return result


def build_summary(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Summary JSON (schema ``heli_suite/summary/v2``) from the run records; ``algos`` is keyed by
    configuration (:func:`config_name`)."""
    rows = [compact_run(r) for r in records]
    by_config: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_config[row["config"]].append(row)
    weak = {str(r["mdp"]): r["final_eval"] for r in rows if r["family"] == "weak" and r["final_eval"]}
    first = records[0] if records else {}
    return {
        "schema": SUMMARY_SCHEMA,
        "generated_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": first.get("machine"),
        "versions": first.get("versions"),
        "git": first.get("git"),
        "runs": rows,
        "algos": {config: group_stats(group) for config, group in sorted(by_config.items())},
        "weak_baseline": weak,
        "data_efficiency": data_efficiency_ratio(rows),
    }
