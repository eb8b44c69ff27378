"""Planning benchmark: the loop's own objective J(θ), exactly as ``learn()`` builds it, on real data sets.

Usage::

    python benchmarks/planning.py --checkpoints DIR --trials 3 5 8 --horizons 25 45 60 [--threads 1 2]
                                  [--optimise 8:60 ...] [--cold] [--repeats R] --out FILE

``DIR`` holds the per-trial checkpoints of one learning run (``benchmarks/pilco_learn.py --checkpoint-dir``,
:class:`~sb3_pilco.pilco.callbacks.CheckpointEveryTrial`). The problem of trial ``k`` is the one that run
optimised before flight ``k``: the data set, the observed starts and the policy of checkpoint ``k − 1``, and
the dynamics and reward GPs of checkpoint ``k`` (fitted before flight ``k``, on the first ``n_train``
transitions). From it :func:`sb3_pilco.pilco.planning.planning_problem` forms the start distribution, the
fitted dynamics GP (exact or sparse, as the loop switched), the reward GP's cost block, and the rollout runs
the controller and the squash, as in ``learn()``.

Per case (trial ``k``, horizon ``H``, threads ``T``), in a subprocess of its own, with ``T`` threads as
``learn()`` sets them (the fused kernel on ``T`` workers, torch on one thread: ``numerics.learning_threads``):

* ``setup_s``: forming the problem (the posteriors, the start distribution), once per optimisation;
* ``J_s``: one evaluation of the objective (``PlanningProblem.objective``) under ``torch.no_grad()``;
  ``J_grad_s``: one with autograd and ``backward()``; medians over ``--repeats``;
* ``J_grad_full_cost_s``: the same ``J + ∇J`` through the full cost block (the trajectory's, whose reward-GP
  cost also computes its variance, as the objective did before 10e4464), timed in turn with ``J_grad_s``
  (one of each per repeat), and ``objective_over_full_cost`` their ratio;
* ``kernel_J_grad_s``: ``benchmarks/moment_matching.py``'s case of the same size (N or M, H, T), in the same
  process, so that ``loop_over_kernel = J_grad_s / kernel_J_grad_s`` compares like with like;
* ``profile_s``: the forward pass split into the controller, the dynamics moment matching and the reward cost
  (each block timed around its calls), and ``backward``;
* with ``--optimise k:H --variant NAME=JSON ... --rounds R``: instead, ``R`` rounds of whole optimisations,
  each variant (PILCO settings such as ``n_threads`` or ``policy_opt_stall``) once per round, in turn, from
  the same warm start: speeds compared as ratios within one run;
* with ``--optimise k:H``: one whole optimisation by :meth:`PILCO._optimise_policy` (as ``learn()``), warm
  from the run's policy (and from a fresh policy with ``--cold``), with J at every evaluation
  (``values``; the best so far is their running minimum), its wall time and the optimiser's bookkeeping
  (wall time less the evaluations).

Every record carries the commit (the tree must be clean unless ``--allow-dirty``), the machine, the load
average and the CPU steal over the case (``/proc/stat``): compare speeds as ratios within one run. Run it
alone (``DEVELOPERS.md``: CPU discipline). ``OMP_WAIT_POLICY`` is recorded: with torch's own threads (before
the kernel workers) and ``PASSIVE``, two threads measured slower than one here (``docs/modules/pilco.md``,
*Speed*).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import statistics
import subprocess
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

SCHEMA = "planning/case/v1"


# ------------------------------------------------------------------------------------------ the problem
def load_problem_state(checkpoints: Path, trial: int) -> Any:
    """The PILCO model as it was when the run optimised the policy of trial ``trial`` (≥ 2)."""
    from stable_baselines3.common.logger import configure

    from sb3_pilco import PILCO

    if trial < 2:
        raise ValueError("trial must be >= 2: the problem of trial k needs the checkpoint of trial k - 1")
    before = PILCO.load(checkpoints / f"pilco_{trial - 1}_trials.zip")
    fitted = PILCO.load(checkpoints / f"pilco_{trial}_trials.zip")
    # the GPs of checkpoint k were fitted on the data of checkpoint k - 1 for the first flight of a new
    # policy; a re-flight (max_reruns > 0) would pair a problem that no optimisation saw
    if fitted._fit_state["n_train"] != before.dataset_size or fitted.flight_log[-1]["rerun"] != 0:
        raise ValueError(
            f"checkpoints {trial - 1} and {trial} are not one optimisation apart (a re-flight, another run)"
        )
    before.dynamics, before.reward_model = fitted.dynamics, fitted.reward_model
    before.set_logger(configure(None, [""]))
    return before


def problem_size(algo: Any) -> dict[str, Any]:
    """``N`` (GP training transitions) and ``M`` (inducing inputs of a sparse GP, else None)."""
    dynamics = algo.dynamics
    return {"N": int(dynamics.num_data), "sparse_M": getattr(dynamics, "num_inducing", None)}


class TimedBlock:
    """A block (callable or controller) whose forward calls add their wall time to ``seconds``."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.seconds = inner, 0.0

    def _timed(self, block: Any) -> Any:
        def call(mean: Any, cov: Any) -> Any:
            start = time.perf_counter()
            try:
                return block(mean, cov)
            finally:
                self.seconds += time.perf_counter() - start

        return call

    def moments_fn(self) -> Any:
        from sb3_pilco.moment_matching import as_block

        return self._timed(as_block(self.inner))


def profile(problem: Any, policy: Any, checkpoint: bool) -> dict[str, float]:
    """One J + ∇J: its forward split into the controller's block, the cost's block and the rest, and backward.

    ``dynamics_moment_matching`` is the rest of the forward pass: the dynamics GP's moment matching, and the
    propagation around it (joint covariances, the first step's argument checks).
    """
    objective_cost = problem.cost if problem.objective_cost is None else problem.objective_cost
    timed_policy, timed_cost = TimedBlock(policy), TimedBlock(objective_cost)
    timed = dataclasses.replace(problem, objective_cost=timed_cost.moments_fn())
    policy.zero_grad()
    start = time.perf_counter()
    total = timed.objective(timed_policy, gradient_checkpointing=checkpoint)
    forward = time.perf_counter() - start
    start = time.perf_counter()
    total.backward()
    backward = time.perf_counter() - start
    return {
        "controller": timed_policy.seconds,
        "reward_cost": timed_cost.seconds,
        "dynamics_moment_matching": forward - timed_policy.seconds - timed_cost.seconds,
        "backward": backward,
    }


def median_time(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def alternating_times(first: Any, second: Any, repeats: int) -> tuple[float, float]:
    """Median seconds of ``first`` and of ``second``, called in turn ``repeats`` times each."""
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for fn, out in zip((first, second), times, strict=True):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    return statistics.median(times[0]), statistics.median(times[1])


def run_case(case: dict[str, Any]) -> dict[str, Any]:
    """Time one case in this process (the subprocess), with ``threads`` T as ``learn()`` sets them.

    The fused kernel on T workers, torch itself on one thread
    (:func:`sb3_pilco.common.numerics.learning_threads`); the variants set their own ``n_threads``.
    """
    from sb3_pilco.common.numerics import learning_threads

    with learning_threads(case["threads"]):
        return _run_case(case)


def _run_case(case: dict[str, Any]) -> dict[str, Any]:
    import torch

    from benchmarks import moment_matching
    from sb3_pilco.pilco import planning

    algo = load_problem_state(Path(case["checkpoints"]), case["trial"])
    horizon = case["H"]
    load_before, cpu_before = os.getloadavg()[0], cpu_times()
    start = time.perf_counter()
    problem = planning.planning_problem(algo, horizon)
    setup_s = time.perf_counter() - start
    policy = algo.policy

    def value() -> None:
        with torch.no_grad():
            problem.objective(policy)

    def value_and_grad() -> None:
        policy.zero_grad()
        problem.objective(policy, gradient_checkpointing=algo.gradient_checkpointing).backward()

    def value_and_grad_full_cost() -> None:
        policy.zero_grad()
        problem.trajectory(policy, gradient_checkpointing=algo.gradient_checkpointing).total.backward()

    value()  # warm-ups, as the kernel benchmark's case has them
    value_and_grad()
    value_and_grad_full_cost()
    objective_s, full_cost_s = alternating_times(value_and_grad, value_and_grad_full_cost, case["repeats"])
    out: dict[str, Any] = {
        **{k: case[k] for k in ("trial", "H", "threads")},
        **problem_size(algo),
        "setup_s": setup_s,
        "J_s": median_time(value, case["repeats"]),
        "J_grad_s": objective_s,
        "J_grad_full_cost_s": full_cost_s,
        "objective_over_full_cost": objective_s / full_cost_s,
        "profile_s": profile(problem, policy, algo.gradient_checkpointing),
    }
    size = out["sparse_M"] or out["N"]
    kernel = moment_matching.run_case(
        {"N": size, "H": horizon, "sparse_M": None, "threads": case["threads"], "repeats": case["repeats"]}
    )
    out["kernel_J_s"], out["kernel_J_grad_s"] = kernel["J_s"], kernel["J_grad_s"]
    out["loop_over_kernel"] = out["J_grad_s"] / kernel["J_grad_s"]
    if case.get("variants"):
        # settings compared as ratios: every variant once per round, in turn, on the same warm problem
        out["variants"] = {name: [] for name in case["variants"]}
        for _ in range(case.get("rounds", 1)):
            for name, settings in case["variants"].items():
                out["variants"][name].append(optimise_with(algo, horizon, settings))
    if case.get("optimise"):
        out["optimisations"] = {"warm": optimise(algo, horizon)}
        if case.get("cold"):
            # a fresh controller as the first optimisation of a run gets it (seeded: the same in every run)
            torch.manual_seed(0)
            start_dist = planning.start_distribution(algo)
            saved = copy.deepcopy(algo.policy.state_dict())
            algo.policy.reset_controller(start_dist.mean, start_dist.cov)
            out["optimisations"]["cold"] = optimise(algo, horizon)
            algo.policy.load_state_dict(saved)
    out["load_avg_1m_before"], out["load_avg_1m_after"] = load_before, os.getloadavg()[0]
    out["cpu_steal"] = steal_fraction(cpu_before, cpu_times())
    return out


def optimise_with(algo: Any, horizon: int, settings: dict[str, Any]) -> dict[str, Any]:
    """:func:`optimise` with PILCO settings changed for it (``n_threads`` as learn() applies it), restored."""
    import torch

    from sb3_pilco.common.numerics import get_kernel_workers, learning_threads

    saved = {key: getattr(algo, key) for key in settings}
    try:
        for key, value in settings.items():
            setattr(algo, key, tuple(value) if isinstance(value, list) else value)
        with learning_threads(algo.n_threads):
            torch.manual_seed(0)  # a restart's perturbation draws from torch's generator: the same for all
            return {
                "settings": settings,
                "torch_threads": torch.get_num_threads(),
                "kernel_workers": get_kernel_workers(),
                **optimise(algo, horizon),
            }
    finally:
        for key, value in saved.items():
            setattr(algo, key, value)


def optimise(algo: Any, horizon: int) -> dict[str, Any]:
    """One optimisation as ``learn()`` runs it; the policy is restored afterwards."""
    saved = copy.deepcopy(algo.policy.state_dict())
    result = algo._optimise_policy(horizon)  # as learn() optimises
    algo.policy.load_state_dict(saved)
    return {
        "seconds": result.seconds,
        "evaluations": result.evaluations,
        "iterations": result.iterations,
        "restarts": result.restarts,
        "failed_evaluations": result.failed_evaluations,
        "initial_J": result.initial_value,
        "best_J": result.best_value,
        "values": list(result.values),
        "stalled": result.stalled,
    }


# ----------------------------------------------------------------------------------------------- driver
def parse_optimise(items: list[str]) -> set[tuple[int, int]]:
    out = set()
    for item in items:
        trial, _, horizon = item.partition(":")
        out.add((int(trial), int(horizon)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", type=Path, help="folder of one run's per-trial checkpoints")
    parser.add_argument("--trials", type=int, nargs="+", default=[3, 5, 8])
    parser.add_argument("--horizons", type=int, nargs="+", default=[25, 45, 60])
    parser.add_argument("--threads", type=int, nargs="+", default=[1])
    parser.add_argument("--optimise", nargs="*", default=[], metavar="K:H", help="also optimise these cases")
    parser.add_argument("--cold", action="store_true", help="optimisations also from a fresh policy")
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="NAME=JSON",
        help='with --optimise: optimise with these settings instead, in turn (JSON: {"n_threads": 2})',
    )
    parser.add_argument("--rounds", type=int, default=1, help="rounds of the variants (alternating)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--allow-dirty", action="store_true")
    parser.add_argument("--_case", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args._case:
        print(json.dumps(run_case(json.loads(args._case))))
        return 0
    if args.checkpoints is None or args.out is None:
        parser.error("--checkpoints and --out are required")
    revision = clean_revision(parser, args.allow_dirty)
    optimise_cases = parse_optimise(args.optimise)
    variants = {}
    for item in args.variant:
        name, _, settings = item.partition("=")
        variants[name] = json.loads(settings)
    records = []
    for threads in args.threads:
        for trial in args.trials:
            for horizon in args.horizons:
                case = {
                    "checkpoints": str(args.checkpoints),
                    "trial": trial,
                    "H": horizon,
                    "threads": threads,
                    "repeats": args.repeats,
                    "optimise": (trial, horizon) in optimise_cases and not variants,
                    "cold": args.cold,
                    "variants": variants if (trial, horizon) in optimise_cases else {},
                    "rounds": args.rounds,
                }
                env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
                proc = subprocess.run(
                    [sys.executable, __file__, "--_case", json.dumps(case)],
                    capture_output=True,
                    text=True,
                    env=env,
                    check=False,
                )
                if proc.returncode != 0:
                    print(proc.stderr, file=sys.stderr)
                    return proc.returncode
                record = {
                    "schema": SCHEMA,
                    **json.loads(proc.stdout.strip().splitlines()[-1]),
                    "checkpoints": str(args.checkpoints),
                    "commit": revision["commit"],
                    "dirty": revision["dirty"],
                    "machine": machine_info(),
                    "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
                    "versions": package_versions(),
                }
                records.append(record)
                print(
                    f"trial {trial} H {horizon} T {threads}: N {record['N']} M {record['sparse_M']} "
                    f"J+dJ {record['J_grad_s']:.2f} s, kernel {record['kernel_J_grad_s']:.2f} s, "
                    f"ratio {record['loop_over_kernel']:.2f}, steal {record['cpu_steal']}",
                    flush=True,
                )
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(records, indent=1, allow_nan=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
