"""``docs/results.md``: the report's Tables 2 and 3 with our numbers beside the published ones, the summary
tables and the figures, all generated from the summary of the suite's run records (a cell without a run reads
"not run"). Tables 2 and 3 compare the unlabelled runs (the suite's protocol); the per-configuration table
also has a row for every labelled configuration."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.suite.config import ALGOS, DT_S, FLIGHT_STEPS

NOT_RUN = "not run"
IMAGE_PREFIX = "heli_suite_"

#: Table 2 of Mediano (2014), "Data-Efficient RL for Autonomous Helicopters", §4.5: Koppejan-Whiteson's MLP
#: (direct policy search, with a dynamics model, with a wind model) and the modified PILCO.
PUBLISHED_TABLE2 = {
    "KW (DPI)": ("-132.6", "~4 × 10^4", "Baseline policy"),
    "KW (dynamics model)": ("-142.25", "~6 × 10^3", "Baseline policy and dynamics ODE structure"),
    "KW (wind model)": ("-126.6", "~6 × 10^3", "Baseline policy, dynamics and wind ODE structure"),
    "Mod. PILCO (2014)": ("-328.0", "≤ 10", "None"),
}
#: Table 3 of the same report: KBSF (Asbah et al., runner-up 2013) and the modified PILCO.
PUBLISHED_TABLE3 = {
    "KBSF": ("8/10", "~10^5"),
    "Mod. PILCO (2014)": ("10/10", "≤ 10"),
}
#: Weak baseline with noise, 2009 MDPs, 30 episodes with the Java RNG (spec heli_competition §9.2).
WEAK_REFERENCE = {
    0: (-23264, 362),
    1: (-78007, 647),
    2: (-47724, 487),
    3: (-33411, 585),
    4: (-98008, 672),
    5: (-91997, 496),
    6: (-23572, 300),
    7: (-90724, 620),
    8: (-16096, 317),
    9: (-105599, 680),
}
LEARNERS = [name for name, spec in ALGOS.items() if spec.family != "weak"]


def fmt_num(value: float | None, digits: int = 0) -> str:
    """A number with thousands separators, or an en dash for ``None``."""
    if value is None:
        return "–"
    if abs(value) >= 1e6:
        return f"{value:.3g}"
    return f"{value:,.{digits}f}"


def fmt_pm(mean: float | None, std: float | None) -> str:
    """``mean ± std``."""
    if mean is None:
        return "–"
    return f"{fmt_num(mean)} ± {fmt_num(std)}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _runs_of(summary: dict[str, Any], algo: str) -> list[dict[str, Any]]:
    """The usable unlabelled runs of ``algo`` (labelled configurations have rows of their own)."""
    usable = ("ok", "partial")
    return [r for r in summary["runs"] if r.get("config", r["algo"]) == algo and r["status"] in usable]


def _trials_cell(summary: dict[str, Any], algo: str) -> str:
    runs = _runs_of(summary, algo)
    if not runs:
        return NOT_RUN
    stats = summary["algos"][algo]["trials_to_success"]
    if stats is None:
        most = max(r["total"].get("trials", r["total"]["episodes"]) for r in runs)
        return f"no 600 s flight in {len(runs)} run(s) (up to {fmt_num(most)} trials)"
    return (
        f"{fmt_num(stats['median'])} (median; {fmt_num(stats['min'])}–{fmt_num(stats['max'])}), "
        f"{stats['n']}/{len(runs)} runs"
    )


def _max_return_cell(summary: dict[str, Any], algo: str) -> str:
    runs = [r for r in _runs_of(summary, algo) if r["best_eval"]]
    if not runs:
        return NOT_RUN
    best = max(runs, key=lambda r: r["best_eval"]["return_mean"])["best_eval"]
    return f"{fmt_pm(best['return_mean'], best['return_std'])} ({best['n_flights']} flights)"


def _success_cell(summary: dict[str, Any], algo: str) -> str:
    runs = _runs_of(summary, algo)
    if not runs:
        return NOT_RUN
    mdps = sorted({r["mdp"] for r in runs})
    hit = sorted({r["mdp"] for r in runs if r["first_success"] is not None})
    n_hit = sum(r["first_success"] is not None for r in runs)
    return f"{len(hit)}/{len(mdps)} MDPs run ({n_hit}/{len(runs)} runs)"


def table2(summary: dict[str, Any]) -> list[str]:
    """Report Table 2 (max return, training trials, prior knowledge) with one column per suite algorithm."""
    ours = [a for a in ["weak", *LEARNERS]]
    header = ["", *PUBLISHED_TABLE2, *[f"ours: {a}" for a in ours]]
    rows = [
        [
            "Max. return",
            *[v[0] for v in PUBLISHED_TABLE2.values()],
            *[_max_return_cell(summary, a) for a in ours],
        ],
        [
            "Training trials",
            *[v[1] for v in PUBLISHED_TABLE2.values()],
            *[
                "0 (no training)" if a == "weak" and _runs_of(summary, a) else _trials_cell(summary, a)
                for a in ours
            ],
        ],
        [
            "Problem-specific prior knowledge",
            *[v[2] for v in PUBLISHED_TABLE2.values()],
            *[ALGOS[a].prior_knowledge for a in ours],
        ],
    ]
    return _table(header, rows)


def table3(summary: dict[str, Any]) -> list[str]:
    """Report Table 3 (success rate over the training MDPs, training trials)."""
    header = ["", *PUBLISHED_TABLE3, *[f"ours: {a}" for a in LEARNERS]]
    rows = [
        [
            "Success rate",
            *[v[0] for v in PUBLISHED_TABLE3.values()],
            *[_success_cell(summary, a) for a in LEARNERS],
        ],
        [
            "Training trials",
            *[v[1] for v in PUBLISHED_TABLE3.values()],
            *[_trials_cell(summary, a) for a in LEARNERS],
        ],
    ]
    return _table(header, rows)


def _stat_cell(stats: dict[str, float] | None, scale: float = 1.0, digits: int = 0) -> str:
    if stats is None:
        return "–"
    return (
        f"{fmt_num(stats['median'] * scale, digits)} "
        f"({fmt_num(stats['min'] * scale, digits)}–{fmt_num(stats['max'] * scale, digits)})"
    )


def algo_table(summary: dict[str, Any]) -> list[str]:
    """One row per algorithm: runs, budget, first full flight (trials, steps, experience, wall), returns."""
    header = [
        "algorithm",
        "runs (MDPs)",
        "budget (steps)",
        "steps done; stopped by",
        "runs with a 600 s training flight",
        "trials to it",
        "env steps to it",
        "experience to it (s)",
        "wall to it (s)",
        "best return (median over runs)",
        "final return (median over runs)",
    ]
    rows = []
    labelled = sorted(c for c in summary["algos"] if c not in ALGOS)
    for algo in [*ALGOS, *labelled]:
        group = summary["algos"].get(algo)
        if group is None:
            rows.append([algo, NOT_RUN, *["–"] * 9])
            continue
        rows.append(
            [
                algo,
                f"{group['n_ok']}/{group['n_runs']} ({', '.join(map(str, group['mdps']))})",
                ", ".join(fmt_num(b) for b in group["budget_steps"]),
                f"{_stat_cell(group['env_steps_done'])}; "
                + ", ".join(f"{k} ×{v}" for k, v in sorted(group["stopped_because"].items())),
                f"{group['n_success']}/{group['n_ok']}",
                _stat_cell(group["trials_to_success"]),
                _stat_cell(group["steps_to_success"]),
                _stat_cell(group["steps_to_success"], DT_S, 1),
                _stat_cell(group["wall_to_success_s"], 1.0, 1),
                _stat_cell(group["best_return"]),
                _stat_cell(group["final_return"]),
            ]
        )
    return _table(header, rows)


def runs_table(summary: dict[str, Any]) -> list[str]:
    """One row per run."""
    header = [
        "run",
        "status",
        "env steps",
        "episodes",
        "wall (s)",
        "first 600 s flight: trial / steps / s",
        "best return (step)",
        "final return",
        "final survival",
    ]
    rows = []
    for r in summary["runs"]:
        if r["status"] not in ("ok", "partial"):
            rows.append([r["run_id"], "error: " + " ".join(r["error"] or []), *["–"] * 7])
            continue
        first = r["first_success"]
        first_cell = (
            "none"
            if first is None
            else (f"{first['trials']} / {fmt_num(first['env_steps'])} / {fmt_num(first['experience_s'], 1)}")
        )
        best, final = r["best_eval"], r["final_eval"]
        rows.append(
            [
                r["run_id"],
                r["stopped_because"] or "ok",
                fmt_num(r["total"]["env_steps"]),
                fmt_num(r["total"]["episodes"]),
                fmt_num(r["total"]["wall_s"], 1),
                first_cell,
                "–"
                if not best
                else f"{fmt_pm(best['return_mean'], best['return_std'])} ({fmt_num(best['env_steps'])})",
                "–" if not final else fmt_pm(final["return_mean"], final["return_std"]),
                "–" if not final else f"{final['survival']:.0%}",
            ]
        )
    return _table(header, rows)


def weak_table(summary: dict[str, Any]) -> list[str]:
    """Our weak-baseline evaluation per MDP beside the reference of spec heli_competition §9.2."""
    header = ["MDP", "ours: return (mean ± std)", "flights", "survival", "reference (Java RNG, 30 episodes)"]
    rows = []
    for mdp, (ref_mean, ref_std) in WEAK_REFERENCE.items():
        ours = summary["weak_baseline"].get(str(mdp))
        if ours is None:
            rows.append([str(mdp), NOT_RUN, "–", "–", fmt_pm(ref_mean, ref_std)])
            continue
        rows.append(
            [
                str(mdp),
                fmt_pm(ours["return_mean"], ours["return_std"]),
                str(ours["n_flights"]),
                f"{ours['survival']:.0%}",
                fmt_pm(ref_mean, ref_std),
            ]
        )
    return _table(header, rows)


def efficiency_text(summary: dict[str, Any]) -> list[str]:
    """The data-efficiency ratio as a sentence."""
    eff = summary["data_efficiency"]
    kind = eff["kind"]
    if kind == "not run":
        return ["PILCO and SAC/PPO were not run on a common MDP: the ratio is not available (not run)."]
    if kind == "PILCO flew no full flight":
        return [
            f"On MDP(s) {eff['mdps']}, PILCO flew no 600 s flight within its budget, so there is no ratio."
        ]
    if kind == "exact":
        return [
            f"On MDP(s) {eff['mdps']}: PILCO needed a median of "
            f"{fmt_num(eff['pilco_median_steps'])} env steps "
            f"to its first 600 s flight; the best SAC/PPO run ({eff['rl_best_algo']}) needed "
            f"{fmt_num(eff['rl_best_steps'])}: a ratio of **{eff['ratio']:.1f}×**."
        ]
    return [
        f"On MDP(s) {eff['mdps']}: PILCO needed a median of {fmt_num(eff['pilco_median_steps'])} env "
        f"steps to its first 600 s flight; no SAC/PPO run flew 600 s within "
        f"{fmt_num(eff['rl_largest_budget'])} steps, "
        f"so the ratio is **> {eff['ratio']:.0f}×** (a lower bound)."
    ]


def generalisation_text(result: dict[str, Any] | None) -> list[str]:
    """The generalisation headline and matrix (survival per MDP)."""
    if result is None:
        return [f"Generalisation matrix: {NOT_RUN} (`heli_suite.py generalise`)."]
    frac = result["fraction_policies_ge80"]
    lines = [
        f"{result['n_policies']} learned policies, each flown {result['n_flights']} times on every MDP "
        f"({result['survival_rule']}).",
        "",
        "Fraction of learned policies surviving ≥ 80% of the tasks: "
        + ("n/a (no learned policies)" if frac is None else f"**{frac:.0%}**")
        + f" (report §4.2: {result['report_fraction']:.0%}).",
        "",
    ]
    header = ["policy", *[f"MDP {m}" for m in result["mdps"]], "tasks survived"]
    rows = [
        [
            f"{r['run_id']}",
            *[f"{c['survival']:.0%}" for c in r["cells"]],
            f"{r['tasks_survived']}/{len(r['cells'])}",
        ]
        for r in result["rows"]
    ]
    return lines + _table(header, rows)


def copy_images(plot_paths: Sequence[Path], images_dir: Path) -> list[str]:
    """Copy the figures into ``images_dir`` (prefixed) and return their names."""
    images_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for path in plot_paths:
        name = IMAGE_PREFIX + Path(path).name
        shutil.copyfile(path, images_dir / name)
        names.append(name)
    return names


def render_results(
    summary: dict[str, Any],
    image_names: Sequence[str],
    generalisation: dict[str, Any] | None,
    images_rel: str,
    source: str,
    notes: Sequence[str] = (),
) -> str:
    """The whole ``docs/results.md`` text; ``notes`` are free-text lines written under "Notes"."""
    machine = summary.get("machine") or {}
    loads = [r["load_avg_1m"] for r in summary["runs"] if r.get("load_avg_1m") is not None]
    load_text = f" 1-min load average at run starts: {min(loads):.1f}–{max(loads):.1f}." if loads else ""
    versions = summary.get("versions") or {}
    git = summary.get("git") or {}
    lines = [
        "# Benchmark results: PILCO vs SAC vs PPO vs the weak baseline on `HeliCompetition-v0`",
        "",
        f"Generated by `benchmarks/heli_suite.py report` from `{source}` ({summary['generated_at']}); "
        "do not edit by hand. Every number below comes from those records; a cell without a run says "
        f'"{NOT_RUN}".',
        "",
        "## Setup",
        "",
        f"- Machine: {machine.get('cpu', '?')}, {machine.get('cpu_count', '?')} logical CPUs "
        f"(shared with other work), {machine.get('platform', '?')}, Python {machine.get('python', '?')}."
        + load_text,
        "- Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items() if v) + ".",
        f"- Code: commit `{git.get('commit')}`" + (" with local changes" if git.get("dirty") else "") + ".",
        "- Protocol: 2009 training MDPs; a *600 s flight* is a training episode of "
        f"{FLIGHT_STEPS} control steps (0.1 s each) without a crash; experience = env steps × 0.1 s; "
        "wall time excludes the checkpoint evaluations. Evaluation: deterministic policy, fresh env per "
        "flight, the run's MDP, seeds "
        "1,000,000 + 1000·seed + i (disjoint from training seeds); SAC/PPO every K steps, PILCO after every "
        "trial; *best* = best checkpoint, *final* = after training, mean ± std over the flights.",
        "- Settings per algorithm: `benchmarks/suite/config.py` (SB3 defaults; tuned = sb3_contract "
        "§8.3/§9.3); "
        "the effective values are in each run JSON under `settings`.",
        "",
        *(["## Notes", "", *[f"- {n}" for n in notes], ""] if notes else []),
        "## Per algorithm",
        "",
        *algo_table(summary),
        "",
        "Cells give median (min–max) over the runs that flew a 600 s training flight.",
        "",
        "## Data efficiency: env steps to the first 10-minute flight",
        "",
        *efficiency_text(summary),
        "",
        "## Report Table 2 (Koppejan–Whiteson vs modified PILCO) with our numbers",
        "",
        *table2(summary),
        "",
        "Published numbers: Mediano (2014), Table 2 (max. return = total reward of the single best "
        "policy in a "
        f"{FLIGHT_STEPS}-step flight). Ours: the best checkpoint's mean ± std over its evaluation flights, "
        "best run; "
        "training trials = trials up to and including the first 600 s training flight (PILCO: flights of a "
        "learned policy, its random initial episodes not counted; SAC/PPO: training episodes).",
        "",
        "## Report Table 3 (KBSF vs modified PILCO) with our numbers",
        "",
        *table3(summary),
        "",
        "Published numbers: Mediano (2014), Table 3 (success rate on the 10 training tasks). Ours: MDPs "
        "on which "
        "some run flew a 600 s training flight, out of the MDPs run.",
        "",
        "## Weak baseline per MDP",
        "",
        *weak_table(summary),
        "",
        "## Figures",
        "",
    ]
    for name in image_names:
        lines += [f"![{name}]({images_rel}/{name})", ""]
    lines += [
        "## Generalisation (report §4.2)",
        "",
        *generalisation_text(generalisation),
        "",
        "## Every run",
        "",
        *runs_table(summary),
        "",
        "Status `partial`: the run's process was killed; its numbers stop at its last checkpoint, which also "
        "stands in for the final evaluation. `max_wall_s`: stopped by the wall-clock cap before the budget.",
        "",
    ]
    return "\n".join(lines)
