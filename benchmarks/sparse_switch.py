"""Where to switch from the exact to the sparse dynamics GP: held-out accuracy and planning cost of both.

Usage::

    python benchmarks/sparse_switch.py --checkpoints DIR --trials 6 7 --thresholds 300 200 --out FILE

``DIR`` holds the per-trial checkpoints of one learning run (``benchmarks/pilco_learn.py --checkpoint-dir``).
For the problem of trial ``k`` (the data of checkpoint ``k − 1``, ``N`` transitions) and each
``sparse_threshold``, the dynamics and reward GPs are fitted as ``learn()`` fits them before flight ``k``
(warm-started from the previous fit; exact up to the threshold, FITC with ``n_inducing`` inducing inputs
above). Each record holds:

* ``heldout_nlpd``: the mean NLPD (report eq. 31) of the transitions that the run added after them (those of
  the later checkpoints: flights the model has not seen), and ``train_nlpd`` on its own data;
* ``J``: the predicted ``J`` of the run's policy at ``H`` (the warm start of that optimisation);
* ``J_grad_s``: the median wall time of ``J + ∇J`` at ``H``, with ``threads`` as ``learn()`` sets them;
* ``fit_s``: the wall time of the fit; ``torch_threads`` and ``kernel_workers`` as the case ran.

pilco-matlab switches when the data outgrow the inducing set, ``N > M`` (``pilco_math.md``, "Sparse"); the
defaults switched at ``N > 300`` with ``M = 200``, so that an exact GP at ``200 < N ≤ 300`` cost up to
``(300/200)² = 2.25`` times the sparse one that replaced it. Records carry the commit (clean tree), the
machine, the load and the CPU steal; run it alone (``DEVELOPERS.md``: CPU discipline).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.suite.records import (  # noqa: E402
    clean_revision,
    cpu_times,
    machine_info,
    package_versions,
    steal_fraction,
)

SCHEMA = "sparse_switch/case/v1"


def heldout_data(checkpoints: Path, n_seen: int) -> Any:
    """The transitions the run added after the first ``n_seen`` (from its last checkpoint)."""
    from sb3_pilco import PILCO

    last = max(checkpoints.glob("pilco_*_trials.zip"), key=lambda p: int(p.stem.split("_")[1]))
    dataset = PILCO.load(last).dataset
    return dataset.select(list(range(n_seen, len(dataset))))


def run_case(
    checkpoints: Path, trial: int, threshold: int, horizon: int, repeats: int, n_threads: Any = "auto"
) -> dict[str, Any]:
    """One (trial, threshold) case: fit as ``learn()`` does, then score and time the fitted model.

    :param n_threads: PILCO's ``n_threads`` for the case (the run's saved setting is replaced).
    """
    import numpy as np
    import torch
    from stable_baselines3.common.logger import configure

    from sb3_pilco import PILCO
    from sb3_pilco.common.numerics import get_kernel_workers, learning_threads
    from sb3_pilco.pilco import planning
    from sb3_pilco.pilco.diagnostics import flight_nlpd

    algo = PILCO.load(checkpoints / f"pilco_{trial - 1}_trials.zip")
    algo.sparse_threshold = threshold
    algo.set_logger(configure(None, [""]))
    algo.n_threads = n_threads
    with learning_threads(algo.n_threads):
        threads = {"torch_threads": torch.get_num_threads(), "kernel_workers": get_kernel_workers()}
        fit_s = algo._fit_models()
        heldout = heldout_data(checkpoints, algo.dataset_size)
        problem = planning.planning_problem(algo, horizon)
        policy = algo.policy

        def value_and_grad() -> float:
            policy.zero_grad()
            total = problem.trajectory(policy).total
            total.backward()
            return float(total.detach())

        value = value_and_grad()  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            value_and_grad()
            times.append(time.perf_counter() - start)
        train = flight_nlpd(algo, algo.dataset)
        held = flight_nlpd(algo, heldout)
    return {
        "trial": trial,
        "sparse_threshold": threshold,
        "H": horizon,
        "N": algo.dataset_size,
        "sparse_M": getattr(algo.dynamics, "num_inducing", None),
        "heldout_n": len(heldout),
        "heldout_nlpd": float(np.mean(held)) if held is not None else None,
        "train_nlpd": float(np.mean(train)) if train is not None else None,
        "J": value,
        "J_grad_s": statistics.median(times),
        "fit_s": fit_s,
        **threads,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", type=Path, required=True)
    parser.add_argument("--trials", type=int, nargs="+", default=[6, 7])
    parser.add_argument("--thresholds", type=int, nargs="+", default=[300, 200])
    parser.add_argument("--horizon", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--n-threads", default="auto", help="PILCO's n_threads: auto or an int")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true")
    args = parser.parse_args(argv)
    revision = clean_revision(parser, args.allow_dirty)
    records = []
    for trial in args.trials:
        for threshold in args.thresholds:
            load_before, cpu_before = os.getloadavg()[0], cpu_times()
            n_threads = args.n_threads if args.n_threads == "auto" else int(args.n_threads)
            record = run_case(args.checkpoints, trial, threshold, args.horizon, args.repeats, n_threads)
            record.update(
                schema=SCHEMA,
                load_avg_1m_before=load_before,
                load_avg_1m_after=os.getloadavg()[0],
                cpu_steal=steal_fraction(cpu_before, cpu_times()),
                checkpoints=str(args.checkpoints),
                commit=revision["commit"],
                dirty=revision["dirty"],
                machine=machine_info(),
                versions=package_versions(),
            )
            records.append(copy.deepcopy(record))
            print(
                f"trial {trial} threshold {threshold}: N {record['N']} M {record['sparse_M']} "
                f"held-out NLPD {record['heldout_nlpd']:.2f} (n {record['heldout_n']}), J {record['J']:.3f}, "
                f"J+dJ {record['J_grad_s']:.2f} s",
                flush=True,
            )
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(records, indent=1, allow_nan=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
