"""Which float code path a seeded PILCO run takes, and what it learns on each.

Learning is chaotic: a last-bit change in a float64 sum changes the next policy, and so every flight after
it. MKL and torch pick their kernels, and with them the order of their sums, by the CPU they run on, so the
same ``seed`` can learn other flights on another machine. This benchmark runs the first ``--trials`` trials
of ``PILCO("MlpPolicy", MDP 0, seed=0)`` once per float path, each in a fresh process (MKL reads
``MKL_CBWR`` when it starts), and records the flights with the machine's instruction sets::

    python benchmarks/float_paths.py --out benchmarks/results/float_paths/<machine>.json

Paths: ``library`` (nothing set: what a user gets), ``avx2_strict`` (``MKL_CBWR=AVX2,STRICT`` and torch's
AVX2 kernels, what ``tests/conftest.py`` sets), ``avx2`` (``MKL_CBWR=AVX2`` without STRICT, whose results
depend on the arrays' alignment) and ``compatible`` (``MKL_CBWR=COMPATIBLE``). Each with the defaults and
with the plain search of the old defaults (``policy_opt_precondition=False, policy_opt_stall=None``).
Flight lengths are the result, not a time: the runs may share the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.suite.records import (  # noqa: E402
    LoadMeter,
    clean_revision,
    machine_info,
    package_versions,
    write_json,
)

SCHEMA = "float_paths/v1"
#: float path → the environment that selects it
PATHS: dict[str, dict[str, str]] = {
    "library": {},
    "avx2_strict": {"MKL_CBWR": "AVX2,STRICT", "ATEN_CPU_CAPABILITY": "avx2"},
    "avx2": {"MKL_CBWR": "AVX2", "ATEN_CPU_CAPABILITY": "avx2"},
    "compatible": {"MKL_CBWR": "COMPATIBLE"},
}
#: settings name → PILCO overrides
SETTINGS: dict[str, dict[str, Any]] = {
    "defaults": {},
    "plain_search": {"policy_opt_precondition": False, "policy_opt_stall": None},
}
#: the environment variables that choose a float path, cleared before each path sets its own
PATH_VARIABLES = ("MKL_CBWR", "ATEN_CPU_CAPABILITY")

CHILD = """
import json, sys
import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import BaseCallback
import heli_gym  # noqa: F401
from sb3_pilco import PILCO

trials, overrides = int(sys.argv[1]), json.loads(sys.argv[2])


class StopAfterTrials(BaseCallback):
    def __init__(self):
        super().__init__()
        self.trials = 0

    def _on_step(self):
        if self.locals["phase"] == "trial" and bool(self.locals["dones"][0]):
            self.trials += 1
        return self.trials < trials


model = PILCO("MlpPolicy", gym.make("HeliCompetition-v0", mdp=0), seed=0, n_threads=1, **overrides)
model.learn(10**9, callback=[StopAfterTrials()])
print(json.dumps({
    "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
    "lengths": [int(e["length"]) for e in model.flight_log],
    "policy_opt_evals": [int(e["policy_opt_evals"]) for e in model.flight_log],
    "predicted_cost": [float(e["predicted_cost"]) for e in model.flight_log],
}))
"""


def run_path(path: str, settings: str, trials: int) -> dict[str, Any]:
    """One seeded run in a fresh process on float path ``path``; its flights."""
    env = {k: v for k, v in os.environ.items() if k not in PATH_VARIABLES}
    env.update(PATHS[path], OMP_NUM_THREADS="1")
    result = subprocess.run(
        [sys.executable, "-c", CHILD, str(trials), json.dumps(SETTINGS[settings])],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        return {"status": "failed", "stderr": result.stderr[-2000:]}
    return {"status": "complete", **json.loads(result.stdout.strip().splitlines()[-1])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--paths", nargs="+", default=list(PATHS), choices=list(PATHS))
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--repeats", type=int, default=1, help="runs per path (a path repeats itself)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true")
    args = parser.parse_args(argv)
    revision = clean_revision(parser, args.allow_dirty)
    load = LoadMeter()
    runs = []
    for settings in args.settings:
        for path in args.paths:
            for repeat in range(args.repeats):
                run = {"settings": settings, "path": path, "env": PATHS[path], "repeat": repeat}
                run.update(run_path(path, settings, args.trials))
                print(json.dumps(run), flush=True)
                runs.append(run)
    doc = {
        "schema": SCHEMA,
        **revision,
        "machine": machine_info(),
        "versions": package_versions(),
        **load.fields(),
        "task": {"mdp": 0, "seed": 0, "policy": "MlpPolicy", "n_threads": 1, "trials": args.trials},
        "runs": runs,
    }
    write_json(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
