"""Generalisation matrix: each saved policy (trained on MDP i) flown on all ten MDPs.

The report (§4.2) finds that "80% of the trained policies perform well (i.e. do not crash) in more than 80% of
the tasks". Here a policy *survives* a task when none of its evaluation flights on it crashes; the headline is
the fraction of policies that survive at least 80% of the tasks flown.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.suite.config import EVAL_SEED_OFFSET
from benchmarks.suite.evaluation import PredictFn, evaluate_flights, sb3_predict_fn, weak_baseline_predict

#: The report's figure: 80% of policies survive more than 80% of the tasks.
REPORT_FRACTION = 0.8
TASK_THRESHOLD = 0.8
#: Generalisation flights use their own seed block, apart from training and the per-run evaluations.
GENERALISATION_SEED_OFFSET = EVAL_SEED_OFFSET + 500_000


def load_predict(record: dict[str, Any], out_dir: Path) -> PredictFn:
    """The deterministic policy of a run record: its saved model (PILCO, SAC, PPO) or the weak baseline."""
    family = record["family"]
    if family == "weak":
        return weak_baseline_predict
    if not record.get("model_path"):
        raise ValueError(f"run {record['run_id']} saved no model; rerun it with --save-models")
    path = Path(out_dir) / record["model_path"]
    if family == "pilco":
        from sb3_pilco import PILCO

        return sb3_predict_fn(PILCO.load(path, device="cpu"))
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.base_class import BaseAlgorithm

    algorithms: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "ppo": PPO}
    model = algorithms[family].load(path, device="cpu")
    stats_file = Path(str(path)[: -len(".zip")] + "_vecnormalize.pkl")
    if not stats_file.exists():
        return sb3_predict_fn(model)
    import pickle

    with stats_file.open("rb") as f:
        norm = pickle.load(f)
    return sb3_predict_fn(model, norm.normalize_obs)


def generalise_one(
    record: dict[str, Any], out_dir: str, mdps: Sequence[int], n_flights: int, env_kwargs: dict[str, Any]
) -> dict[str, Any]:
    """One row of the matrix: the policy of ``record`` flown ``n_flights`` times on each MDP."""
    import torch

    torch.set_num_threads(1)
    predict = load_predict(record, Path(out_dir))
    seeds = [GENERALISATION_SEED_OFFSET + i for i in range(n_flights)]
    cells = []
    for mdp in mdps:
        stats = evaluate_flights(predict, mdp, seeds, env_kwargs).to_dict()
        cells.append(
            {
                "mdp": mdp,
                **{
                    k: stats[k] for k in ("return_mean", "return_std", "length_mean", "survival", "n_flights")
                },
            }
        )
    survived = [c["survival"] == 1.0 for c in cells]
    return {
        "run_id": record["run_id"],
        "algo": record["algo"],
        "train_mdp": record["mdp"],
        "seed": record["seed"],
        "cells": cells,
        "tasks_survived": int(sum(survived)),
        "fraction_tasks_survived": float(np.mean(survived)) if survived else 0.0,
    }


def generalisation_matrix(
    records: Sequence[dict[str, Any]],
    out_dir: Path,
    mdps: Sequence[int],
    n_flights: int,
    env_kwargs: dict[str, Any] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """The matrix over ``records`` (one row each) and the headline fractions.

    :return: ``{"mdps", "n_flights", "rows", "fraction_policies_ge80", "report_fraction", ...}``.
    """
    args = [(r, str(out_dir), list(mdps), n_flights, dict(env_kwargs or {})) for r in records]
    if workers > 1 and len(args) > 1:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            rows = list(pool.map(generalise_one, *zip(*args, strict=True)))
    else:
        rows = [generalise_one(*a) for a in args]
    learned = [r for r in rows if r["algo"] != "weak"]
    fractions = [r["fraction_tasks_survived"] for r in learned]
    return {
        "mdps": list(mdps),
        "n_flights": n_flights,
        "survival_rule": "a policy survives a task when none of its flights on it crashes",
        "rows": rows,
        "n_policies": len(learned),
        "fraction_policies_ge80": float(np.mean([f >= TASK_THRESHOLD for f in fractions]))
        if fractions
        else None,
        "report_fraction": REPORT_FRACTION,
    }


def plot_generalisation(result: dict[str, Any], path: Path) -> Path:
    """Two heatmaps (rows: policies, columns: MDPs): survival fraction, and log10 of the cost (−return)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    mdps = result["mdps"]
    labels = [f"{r['algo']} (MDP {r['train_mdp']}, s{r['seed']})" for r in rows]
    survival = np.array([[c["survival"] for c in r["cells"]] for r in rows], dtype=float).reshape(
        len(rows), -1
    )
    cost = np.array([[-c["return_mean"] for c in r["cells"]] for r in rows], dtype=float).reshape(
        len(rows), -1
    )
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.45 * max(len(rows), 3) + 1.8))
    panels = (
        (survival, "survival (fraction of flights)", "RdYlGn", 0.0, 1.0),
        (np.log10(np.maximum(cost, 1.0)), "log10(−return)", "viridis_r", 2.0, 7.1),
    )
    for ax, (data, title, cmap, vmin, vmax) in zip(axes, panels, strict=True):
        image = ax.imshow(data, aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
        ax.set_xticks(range(len(mdps)), [str(m) for m in mdps])
        ax.set_yticks(range(len(rows)), labels, fontsize=7)
        ax.set_xlabel("MDP flown")
        ax.set_title(title, fontsize=9)
        for (i, j), value in np.ndenumerate(data):
            ax.text(
                j,
                i,
                f"{value:.1f}" if cmap != "RdYlGn" else f"{value:.0%}",
                ha="center",
                va="center",
                fontsize=6,
            )
        fig.colorbar(image, ax=ax, fraction=0.04)
    frac = result.get("fraction_policies_ge80")
    headline = "n/a" if frac is None else f"{frac:.0%}"
    fig.suptitle(
        f"Generalisation: {headline} of learned policies survive ≥80% of tasks (report: 80%)", fontsize=10
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
