"""Benchmark suite: PILCO (linear, RBF), SB3 SAC and PPO (defaults, tuned) and the weak baseline on
``HeliCompetition-v0``.

Subcommands (``python benchmarks/heli_suite.py SUBCOMMAND --help``):

* ``run``: the sweep (algorithms × MDPs × seeds), one JSON per run, then ``summary.json`` and the figures.
* ``summarize``: rebuild ``summary.json`` and the figures from the run records (``--records`` folders).
* ``generalise``: fly the saved policies of the runs on all MDPs (heatmap, fraction surviving ≥ 80% of tasks).
* ``report``: write ``docs/results.md`` (ours beside the published Tables 2 and 3) and copy the figures, all
  built from the run records (``--records``; default ``--out`` and :data:`COMMITTED_RECORDS`), PILCO's
  current defaults chosen by their settings (``benchmarks/suite/selection.py``).

See ``benchmarks/README.md`` for the output layout and the JSON fields.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.suite.backends import BACKENDS, run_many  # noqa: E402
from benchmarks.suite.config import ALGOS, ALL_MDPS, CODE_FILES, RunSpec, resolve_per_algo  # noqa: E402
from benchmarks.suite.records import REPO_ROOT, code_key, load_records, read_json, write_json  # noqa: E402
from benchmarks.suite.skip import pending  # noqa: E402
from benchmarks.suite.tasks import select_tasks  # noqa: E402

DEFAULT_OUT = Path("benchmarks/results/suite")
#: The committed suite records (``summarize`` and ``report`` read them beside ``<out>/runs``): SAC, PPO and
#: weak-baseline records made elsewhere, and every PILCO suite record (``pilco_learn.py`` runs and the
#: ``pilco_learn/run/v1`` runs converted by ``benchmarks/suite/convert.py``).
COMMITTED_RECORDS = (
    REPO_ROOT / "benchmarks" / "results" / "suite" / "records",
    REPO_ROOT / "benchmarks" / "results" / "pilco_learn_suite",
)


# --- argument helpers ---------------------------------------------------------------------------
def parse_key_values(items: Sequence[str] | None, kind: type = int) -> dict[str, Any]:
    """``["sac=100000", "pilco=3000"]`` to a dict (algorithms or families)."""
    result: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        known = set(ALGOS) | {a.family for a in ALGOS.values()}
        if not sep or key not in known:
            raise argparse.ArgumentTypeError(
                f"expected ALGO=VALUE with ALGO in {sorted(known)}, got {item!r}"
            )
        result[key] = json.loads(value) if kind is dict else kind(value)
    return result


def parse_algos(names: Sequence[str]) -> list[str]:
    """Algorithm names; ``all`` expands to every algorithm, a family name (``sac``) to its variants."""
    out: list[str] = []
    for name in names:
        if name == "all":
            out += list(ALGOS)
        elif name in ALGOS:
            out.append(name)
        elif any(a.family == name for a in ALGOS.values()):
            out += [a.name for a in ALGOS.values() if a.family == name]
        else:
            raise SystemExit(f"unknown algorithm {name!r}; choose from {sorted(ALGOS)}, a family or 'all'")
    return list(dict.fromkeys(out))


def parse_mdps(values: Sequence[str]) -> list[int]:
    """MDP numbers; ``all`` is 0..9; none: only sampled tasks."""
    if list(values) == ["all"]:
        return list(ALL_MDPS)
    mdps = [int(v) for v in values]
    bad = [m for m in mdps if m not in ALL_MDPS]
    if bad:
        raise SystemExit(f"MDPs must be in 0..9, got {bad}")
    return mdps


def _applies(choice: str, algo: str) -> bool:
    return choice == "all" or (choice != "none" and ALGOS[algo].family == choice)


def build_specs(args: argparse.Namespace) -> list[RunSpec]:
    """The runs of a ``run`` invocation (the weak baseline runs once per MDP: it has no seed dependence
    beyond its evaluation flights, which use seed 0)."""
    budgets = parse_key_values(args.budget)
    every = parse_key_values(args.eval_every)
    extra = parse_key_values(args.algo_kwargs, dict)
    env_kwargs = json.loads(args.env_kwargs)
    tasks = select_tasks(parse_mdps(args.mdps), args.sampled_tasks, args.only_sampled)
    specs = []
    for algo in parse_algos(args.algos):
        spec = ALGOS[algo]
        seeds = [0] if spec.family == "weak" else args.seeds
        for task in tasks:
            for seed in seeds:
                specs.append(
                    RunSpec(
                        algo=algo,
                        mdp=task.mdp,
                        seed=seed,
                        budget_steps=resolve_per_algo(budgets, algo, spec.default_budget),
                        eval_every=resolve_per_algo(every, algo, spec.default_eval_every),
                        eval_episodes=args.eval_episodes,
                        curve_episodes=args.curve_episodes,
                        out_dir=str(args.out),
                        env_kwargs=env_kwargs,
                        extra_kwargs=extra.get(algo, extra.get(spec.family, {})),
                        stop_on_success=_applies(args.stop_on_success, algo),
                        max_wall_s=args.max_wall_s,
                        save_model=_applies(args.save_models, algo),
                        torch_threads=args.torch_threads,
                        vec_env=args.vec_env,
                        resume=not args.no_resume,
                        task=task.name,
                        wind_params=task.wind_params,
                        label=args.label,
                        extra_trials=args.extra_trials,
                        max_trials=args.max_trials,
                    )
                )
    if args.skip_existing:
        specs = pending(specs, code_key(extra=CODE_FILES))
    return specs


def print_record(record: dict[str, Any]) -> None:
    """One progress line per finished run."""
    if record["status"] not in ("ok", "partial"):
        last = (record["error"] or "").strip().splitlines()[-1:]
        print(f"[error] {record['run_id']}: {' '.join(last)}", flush=True)
        return
    first = record["first_success"]
    hit = (
        "no 600 s flight"
        if first is None
        else f"600 s flight at trial {first['trial']}, step {first['env_steps']}"
    )
    final = record["final_eval"]
    evaluated = (
        ""
        if final is None
        else f"; final return {final['return_mean']:.4g} ± {final['return_std']:.3g}, "
        f"survival {final['survival']:.0%}"
    )
    print(
        f"[done] {record['run_id']}: {record['total']['env_steps']} steps, "
        f"{record['total']['wall_s']:.0f} s, {hit}{evaluated}",
        flush=True,
    )


# --- subcommands --------------------------------------------------------------------------------
def summarize(out: Path, folders: Sequence[Path] | None = None) -> dict[str, Any]:
    """Build ``out/summary.json`` and the figures under ``out/plots`` from the run records of ``folders``.

    :param folders: suite output folders or folders of records (``records.load_records``); default ``[out]``.
    """
    from benchmarks.suite.plots import make_all_plots
    from benchmarks.suite.summary import build_summary

    sources = [out] if folders is None else list(folders)
    records = load_records(sources)
    summary = build_summary(records)
    summary["sources"] = [str(folder) for folder in sources]
    summary["plots"] = [str(p.relative_to(out)) for p in make_all_plots(records, out / "plots")]
    write_json(out / "summary.json", summary)
    return summary


def record_folders(args: argparse.Namespace) -> list[Path]:
    """The folders ``summarize`` and ``report`` read: ``--records``, else ``--out`` and the committed ones."""
    return list(args.records) if args.records else [Path(args.out), *COMMITTED_RECORDS]


def cmd_run(args: argparse.Namespace) -> int:
    specs = build_specs(args)
    print(
        f"{len(specs)} run(s), backend {args.backend}, {args.workers} worker(s), out {args.out}", flush=True
    )
    records = run_many(specs, workers=args.workers, backend=args.backend, report=print_record)
    if not args.no_summary:
        summarize(Path(args.out))
    return 0 if all(r["status"] == "ok" for r in records) else 1


def cmd_summarize(args: argparse.Namespace) -> int:
    summary = summarize(Path(args.out), record_folders(args))
    print(f"{len(summary['runs'])} run(s) summarised into {Path(args.out) / 'summary.json'}")
    return 0


def cmd_generalise(args: argparse.Namespace) -> int:
    from benchmarks.suite.generalisation import generalisation_matrix, plot_generalisation

    out = Path(args.out)
    algos = set(parse_algos(args.algos))
    records = [
        r for r in load_records([out]) if r["status"] == "ok" and r["algo"] in algos and r.get("model_path")
    ]
    if args.include_weak:
        records += [r for r in load_records([out]) if r["family"] == "weak" and r["status"] == "ok"][:1]
    if not records:
        print("no saved policies to generalise (run PILCO with --save-models pilco first)")
        return 1
    result = generalisation_matrix(
        records, out, parse_mdps(args.mdps), args.flights, json.loads(args.env_kwargs), workers=args.workers
    )
    write_json(out / "generalisation.json", result)
    plot_generalisation(result, out / "plots" / "generalisation.png")
    print(
        f"generalisation: {result['n_policies']} policies, fraction surviving >= 80% of tasks: "
        f"{result['fraction_policies_ge80']}"
    )
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from benchmarks.suite.plots import plot_pilco_flights
    from benchmarks.suite.report import copy_images, render_results
    from benchmarks.suite.selection import select

    out = Path(args.out)
    folders = record_folders(args)
    summary = summarize(out, folders)
    selection = select(load_records(folders))
    plots = [out / p for p in summary.get("plots", [])]
    pilco = selection.group(selection.configuration.name)
    if pilco is not None and pilco.records:
        plots.insert(0, plot_pilco_flights(pilco.records, out / "plots" / "pilco_defaults_flights.png"))
    gen_path = Path(args.generalisation) if args.generalisation else out / "generalisation.json"
    generalisation = read_json(gen_path) if gen_path.exists() else None
    if generalisation is not None and (gen_path.parent / "plots" / "generalisation.png").exists():
        plots.append(gen_path.parent / "plots" / "generalisation.png")
    doc = Path(args.doc)
    images = Path(args.images)
    names = copy_images(plots, images)
    rel = Path(_relpath(images, doc.parent))
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(
        render_results(
            selection,
            sources=[_display(folder) for folder in folders],
            image_names=names,
            images_rel=rel.as_posix(),
            generalisation=generalisation,
        )
    )
    print(f"wrote {doc} and {len(names)} figure(s) into {images}")
    return 0


def _display(path: Path) -> str:
    """A folder as the report names it: relative to the repository when it is inside it."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def _relpath(target: Path, start: Path) -> str:
    import os

    return os.path.relpath(target.resolve(), start.resolve())


# --- parser -------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The CLI."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a sweep")
    run.add_argument("--algos", nargs="+", default=["all"], help=f"from {list(ALGOS)}, a family, or all")
    run.add_argument("--mdps", nargs="*", default=["0"], help="MDP numbers 0..9, or all (none: sampled only)")
    run.add_argument(
        "--sampled-tasks", type=int, default=0, help="also this many tasks drawn by sample_wind_params"
    )
    run.add_argument("--only-sampled", type=int, nargs="*", default=None, help="indices of sampled tasks")
    run.add_argument("--label", default="", help="name of this configuration (part of the run ids)")
    run.add_argument(
        "--extra-trials",
        type=int,
        default=0,
        help="with --stop-on-success: trials after the first 600 s flight",
    )
    run.add_argument(
        "--max-trials", type=int, default=0, help="stop after this many trials without a 600 s flight (0: no)"
    )
    run.add_argument("--seeds", nargs="+", type=int, default=[0])
    run.add_argument(
        "--budget",
        nargs="*",
        metavar="ALGO=STEPS",
        help="training env steps per algorithm or family, e.g. sac=100000 ppo=500000 pilco=30000",
    )
    run.add_argument(
        "--eval-every",
        nargs="*",
        metavar="ALGO=STEPS",
        help="env steps between checkpoints (SAC/PPO; PILCO evaluates after every trial)",
    )
    run.add_argument("--eval-episodes", type=int, default=10, help="flights of the final evaluation")
    run.add_argument("--curve-episodes", type=int, default=10, help="flights per learning-curve checkpoint")
    run.add_argument(
        "--algo-kwargs",
        nargs="*",
        metavar="ALGO=JSON",
        help="constructor overrides, e.g. pilco-linear='{\"horizon\": 40}'",
    )
    run.add_argument(
        "--env-kwargs", default="{}", help="JSON of extra gym.make kwargs (training and evaluation)"
    )
    run.add_argument(
        "--stop-on-success",
        choices=["pilco", "sac", "ppo", "all", "none"],
        default="pilco",
        help="stop at the first 600 s training flight (default: PILCO, as in the report)",
    )
    run.add_argument("--save-models", choices=["pilco", "sac", "ppo", "all", "none"], default="pilco")
    run.add_argument(
        "--max-wall-s", type=float, default=0.0, help="stop any training after this long (0: never)"
    )
    run.add_argument("--torch-threads", type=int, default=1)
    run.add_argument(
        "--vec-env",
        choices=["auto", "dummy", "heli"],
        default="auto",
        help="PPO with several envs: HeliVecEnv (heli), DummyVecEnv (dummy), or HeliVecEnv if present",
    )
    run.add_argument("--out", type=Path, default=DEFAULT_OUT)
    run.add_argument("--workers", type=int, default=1)
    run.add_argument("--backend", choices=BACKENDS, default="process")
    run.add_argument(
        "--skip-existing",
        action="store_true",
        help="skip runs whose record is complete (status ok), with the same spec, made by the same code",
    )
    run.add_argument(
        "--no-resume",
        action="store_true",
        help="SAC/PPO: start over instead of going on from the run's resume state (<out>/resume/<run_id>/)",
    )
    run.add_argument("--no-summary", action="store_true", help="do not rebuild summary.json and the figures")
    run.set_defaults(func=cmd_run)

    records_help = (
        "folders of run records (default: --out, benchmarks/results/suite/records and "
        "benchmarks/results/pilco_learn_suite)"
    )
    summ = sub.add_parser("summarize", help="rebuild summary.json and the figures")
    summ.add_argument("--out", type=Path, default=DEFAULT_OUT)
    summ.add_argument("--records", type=Path, nargs="+", default=None, help=records_help)
    summ.set_defaults(func=cmd_summarize)

    gen = sub.add_parser("generalise", help="fly saved policies on all MDPs")
    gen.add_argument("--out", type=Path, default=DEFAULT_OUT)
    gen.add_argument("--algos", nargs="+", default=["pilco"])
    gen.add_argument("--mdps", nargs="+", default=["all"])
    gen.add_argument("--flights", type=int, default=5, help="flights per (policy, MDP)")
    gen.add_argument("--include-weak", action="store_true", help="add the weak baseline as a reference row")
    gen.add_argument("--env-kwargs", default="{}")
    gen.add_argument("--workers", type=int, default=1)
    gen.set_defaults(func=cmd_generalise)

    rep = sub.add_parser("report", help="write docs/results.md")
    rep.add_argument("--out", type=Path, default=DEFAULT_OUT)
    rep.add_argument("--doc", type=Path, default=Path("docs/results.md"))
    rep.add_argument("--images", type=Path, default=Path("docs/images"))
    rep.add_argument("--records", type=Path, nargs="+", default=None, help=records_help)
    rep.add_argument(
        "--generalisation",
        type=Path,
        default=None,
        help="the generalisation matrix (default: <out>/generalisation.json); rows of other runs left out",
    )
    rep.set_defaults(func=cmd_report)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
