"""Speed and memory of the moment-matched rollout J(θ) and J + ∇θJ at helicopter sizes.

Usage::

    python benchmarks/moment_matching.py [--n N ...] [--horizon H ...] [--sparse M] [--threads T ...]
                                         [--repeats R] --out FILE

Problem (``pilco_math.md`` §7, the 2014 helicopter agent): state D = 12, action U = 4, GP input F = 16, E = 12
delta-target outputs; a linear policy ``4 x 12 + 4`` (W ~ 0.01 N(0,1), b = 0) with the trapezoid squash
(gSat) to [-1, 1]; the saturating cost of width 1 on all 12 states (W = I, target 0); μ₀ = 0, Σ₀ = 1e-4 I.
The dynamics GP is synthetic but realistic: inputs ~ 0.5 N(0, 1), lengthscales ~ U(1, 3), signal variances
~ U(0.1, 1), noise 1 % of the signal variance, targets 0.05 N(0, 1), β and K̃⁻¹ from an actual Cholesky of
K + σ²I. A sparse case (``--sparse M``, default 200; 0 turns it off; only for N > M) uses a FITC-shaped
posterior with M inducing inputs built the same way (the moment matching only sees the M points).

Each case runs in its own subprocess (so its peak RSS is clean) with T threads as ``learn()`` sets them
(the fused kernel on T workers, torch on one: ``numerics.learning_threads``) and
``OMP_NUM_THREADS = MKL_NUM_THREADS = T``. ``J_s`` is one rollout under ``torch.no_grad()``; ``J_grad_s`` one
rollout with autograd plus ``backward()`` (``checkpoint=False``: the fused second-moment kernel stores
only O(E² (N + F²)) per step, so checkpointing would cost time without a memory need). Both are medians
over the repeats, after one warm-up of each; big cases use fewer repeats (at least 1) to stay within about a
minute (``repeats`` records how many). ``peak_mem_mb`` is the peak RSS of the case process (torch import and
data included). Output: a JSON list, one record per case, with the keys ``N, H, E, F, sparse_M, threads,
J_s, J_grad_s, peak_mem_mb, torch, machine`` and, to read wall times on a shared machine, ``repeats``,
``J_cpu_s``/``J_grad_cpu_s`` (medians of the process CPU time, all threads), ``load_avg_1min`` (at the
start of the case) and ``omp_wait_policy`` (the inherited ``OMP_WAIT_POLICY``). Since torch itself runs on one
thread, the wait policy no longer matters here; before the kernel workers, with torch's own threads and
libgomp's default (spinning) wait, a thread whose partner was descheduled spun at every barrier, which
measured 10-30x more CPU time for 2 threads on an oversubscribed 2-core box.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: pilco-matlab under Octave, 1 thread (the brief's reference): (N, H) -> (J s, J + ∇J s)
OCTAVE = {
    (300, 10): (0.82, 1.94),
    (300, 40): (3.25, 7.84),
    (1000, 10): (11.1, 13.2),
    (1000, 40): (34.1, 44.5),
}
STATE, ACTION, OUTPUTS = 12, 4, 12
CASE_BUDGET_S = 60.0


def machine() -> str:
    """CPU model, core count and OS, e.g. ``Intel(R) Xeon(R) Processor, 2 cores, Linux-...``."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, {platform.platform()}"


def build_problem(n_points: int, seed: int = 0):
    """The helicopter-sized posterior (n_points inputs), policy, cost and start distribution."""
    import torch

    from sb3_pilco.controllers import LinearController, SquashedController
    from sb3_pilco.costs import SaturatingCost
    from sb3_pilco.moment_matching import GPPosterior

    f64 = torch.float64
    gen = torch.Generator().manual_seed(seed)
    n_in = STATE + ACTION
    inputs = 0.5 * torch.randn(n_points, n_in, dtype=f64, generator=gen)
    lengthscales = 1.0 + 2.0 * torch.rand(OUTPUTS, n_in, dtype=f64, generator=gen)
    signal_var = 0.1 + 0.9 * torch.rand(OUTPUTS, dtype=f64, generator=gen)
    noise_var = 0.01 * signal_var
    scaled = inputs[None] / lengthscales[:, None, :]  # E x N x F
    sq = scaled.square().sum(-1)
    dist = (sq[:, :, None] + sq[:, None, :] - 2.0 * scaled @ scaled.mT).clamp_min(0.0)
    gram = signal_var[:, None, None] * torch.exp(-0.5 * dist) + noise_var[:, None, None] * torch.eye(
        n_points, dtype=f64
    )
    chol = torch.linalg.cholesky(gram)
    k_inv = torch.cholesky_inverse(chol)
    targets = 0.05 * torch.randn(OUTPUTS, n_points, 1, dtype=f64, generator=gen)
    beta = torch.cholesky_solve(targets, chol)[..., 0]
    posterior = GPPosterior(
        inputs,
        beta,
        0.5 * (k_inv + k_inv.mT),
        lengthscales,
        signal_var,
        noise_var,
        torch.zeros(OUTPUTS, dtype=f64),
    )
    policy = SquashedController(
        LinearController(STATE, ACTION, init_std=0.01, generator=gen), [-1.0] * ACTION, [1.0] * ACTION
    )
    cost = SaturatingCost(torch.zeros(STATE, dtype=f64), width=1.0)
    return posterior, policy, cost, torch.zeros(STATE, dtype=f64), 1e-4 * torch.eye(STATE, dtype=f64)


def run_case(case: dict) -> dict:
    """Time one case in this process, with its threads as ``learn()`` sets them (called in the subprocess).

    ``threads`` T: the fused kernel on T workers, torch itself on one thread
    (:func:`sb3_pilco.common.numerics.learning_threads`).
    """
    from sb3_pilco.common.numerics import learning_threads

    with learning_threads(case["threads"]):
        return _run_case(case)


def _run_case(case: dict) -> dict:
    import torch

    from sb3_pilco.trajectory import rollout

    n_model = case["sparse_M"] or case["N"]
    posterior, policy, cost, mean0, cov0 = build_problem(n_model)
    horizon = case["H"]

    def value() -> float:
        with torch.no_grad():
            return rollout(
                mean0, cov0, policy=policy, dynamics=posterior, cost=cost, horizon=horizon
            ).total.item()

    def value_and_grad() -> float:
        policy.zero_grad()
        total = rollout(
            mean0, cov0, policy=policy, dynamics=posterior, cost=cost, horizon=horizon, checkpoint=False
        ).total
        total.backward()
        return total.item()

    cpu: dict[str, list[float]] = {"J": [], "G": []}

    def timed(fn, key: str | None = None) -> float:
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        if key is not None:
            cpu[key].append(time.process_time() - start_cpu)
        return time.perf_counter() - start

    load = os.getloadavg()[0]
    warm = timed(value) + timed(value_and_grad)
    repeats = max(1, min(case["repeats"], int(CASE_BUDGET_S / max(warm, 1e-9))))
    j_times = [timed(value, "J") for _ in range(repeats)]
    g_times = [timed(value_and_grad, "G") for _ in range(repeats)]
    return {
        "N": case["N"],
        "H": horizon,
        "E": OUTPUTS,
        "F": STATE + ACTION,
        "sparse_M": case["sparse_M"],
        "threads": case["threads"],
        "J_s": statistics.median(j_times),
        "J_grad_s": statistics.median(g_times),
        "peak_mem_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "torch": torch.__version__,
        "machine": machine(),
        "repeats": repeats,
        "J_cpu_s": statistics.median(cpu["J"]),
        "J_grad_cpu_s": statistics.median(cpu["G"]),
        "load_avg_1min": load,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
    }


def cases(args: argparse.Namespace) -> list[dict]:
    out = []
    for threads in args.threads:
        for n in args.n:
            for horizon in args.horizon:
                out.append(
                    {"N": n, "H": horizon, "sparse_M": None, "threads": threads, "repeats": args.repeats}
                )
                if args.sparse and n > args.sparse:
                    out.append(
                        {
                            "N": n,
                            "H": horizon,
                            "sparse_M": args.sparse,
                            "threads": threads,
                            "repeats": args.repeats,
                        }
                    )
    return out


def table(records: list[dict]) -> str:
    lines = [
        "| N | M | H | threads | J [s] | J+∇J [s] | CPU J / J+∇J [s] | peak MB | load | Octave J / J+∇J |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in records:
        ref = OCTAVE.get((r["N"], r["H"])) if r["sparse_M"] is None else None
        ref_s = f"{ref[0]:.2f} / {ref[1]:.2f}" if ref else ""
        lines.append(
            f"| {r['N']} | {r['sparse_M'] or ''} | {r['H']} | {r['threads']} "
            f"| {r['J_s']:.3f} | {r['J_grad_s']:.3f} | {r['J_cpu_s']:.3f} / {r['J_grad_cpu_s']:.3f} "
            f"| {r['peak_mem_mb']:.0f} | {r['load_avg_1min']:.1f} | {ref_s} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[100, 300, 1000], help="GP training points N")
    parser.add_argument("--horizon", type=int, nargs="+", default=[10, 40], help="rollout horizons H")
    parser.add_argument(
        "--sparse", type=int, default=200, help="inducing inputs M of the sparse cases (0: none)"
    )
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch intra-op threads")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per case (median reported)")
    parser.add_argument("--out", type=Path, required=True, help="JSON output file")
    parser.add_argument("--_case", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args._case:
        print(json.dumps(run_case(json.loads(args._case))))
        return 0
    from benchmarks.suite.records import git_revision

    revision = git_revision()  # the commit every record was measured at, and whether the tree was clean
    records = []
    for case in cases(args):
        env = dict(os.environ, OMP_NUM_THREADS=str(case["threads"]), MKL_NUM_THREADS=str(case["threads"]))
        proc = subprocess.run(
            [sys.executable, __file__, "--out", os.devnull, "--_case", json.dumps(case)],
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            print(f"case {case} failed:\n{proc.stderr}", file=sys.stderr)
            return 1
        record = {**json.loads(proc.stdout.strip().splitlines()[-1]), "git": revision}
        records.append(record)
        print(table([record]).splitlines()[-1], flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(records, indent=2) + "\n")
    print(table(records))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    raise SystemExit(main())
