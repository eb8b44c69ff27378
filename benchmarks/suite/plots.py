"""Figures of the suite (matplotlib, headless PNG), from the run records.

* :func:`plot_flight_time` - flight time vs experience per trial (report Figures 12, 15, 21): one panel per
  learning run, the evaluation flight time (mean ± std) after each trial or checkpoint, the training flights
  as dots, the 600 s limit dashed, an arrow at the first full-length training flight.
* :func:`plot_return_vs_experience` - return vs experience (report Figure 22): each run's final return
  (mean ± std) against the experience it used to reach its first full-length flight.
* :func:`plot_learning_curves` - SAC, PPO and PILCO on one log-scaled env-steps axis per MDP, with the weak
  baseline dashed.
* :func:`plot_pilco_flights` - PILCO's flights from its flight log (report Figure 21): the length of each
  trial's flight against the experience by its end, one panel per MDP, one line per seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.suite.config import ALGOS, DT_S, FLIGHT_STEPS  # noqa: E402

#: A fixed colour per algorithm so every figure reads the same.
COLORS = {
    "weak": "black",
    "pilco-linear": "tab:blue",
    "pilco-rbf": "tab:cyan",
    "sac-default": "tab:red",
    "sac-tuned": "tab:orange",
    "ppo-default": "tab:green",
    "ppo-tuned": "tab:olive",
}
ORDER = list(ALGOS)
MAX_PANELS = 12
MAX_DOTS = 300


def _color(algo: str) -> str:
    return COLORS.get(algo, "tab:gray")


def _learning_runs(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    runs = [
        r for r in records if r["status"] in ("ok", "partial") and r["family"] != "weak" and r.get("curve")
    ]
    return sorted(
        runs, key=lambda r: (ORDER.index(r["algo"]) if r["algo"] in ORDER else 99, r["mdp"], r["seed"])
    )


def _empty(path: Path, message: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.text(0.5, 0.5, message, ha="center", va="center")
    ax.set_axis_off()
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _flight_panel(ax: Any, record: dict[str, Any]) -> None:
    limit_s = record.get("flight_steps", FLIGHT_STEPS) * DT_S
    curve = record["curve"]
    x = np.array([p["experience_s"] for p in curve])
    y = np.array([p["flight_time_mean_s"] for p in curve])
    err = np.array([p["length_std"] * DT_S for p in curve])
    color = _color(record["algo"])
    ax.errorbar(x, y, yerr=err, color=color, marker="o", ms=3, capsize=2, lw=1, label="evaluation")
    episodes = record.get("training_episodes") or []
    if 0 < len(episodes) <= MAX_DOTS:
        ex = [e["env_steps"] * DT_S for e in episodes]
        ey = [e["length"] * DT_S for e in episodes]
        ax.plot(ex, ey, ".", color="0.55", ms=4, label="training flight")
    ax.axhline(limit_s, ls="--", color="k", lw=0.8)
    first = record.get("first_success")
    if first is not None:
        ax.annotate(
            "",
            xy=(first["experience_s"], limit_s),
            xytext=(first["experience_s"], 0.75 * limit_s),
            arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.5},
        )
    if x.max(initial=0.0) > 2_000:
        ax.set_xscale("symlog", linthresh=10.0)
        ax.set_xlim(left=0.0)
    # Zoom in on short flights (the 600 s line then lies above the frame and is named in the title).
    top = max(float((y + err).max(initial=0.0)), max((e["length"] * DT_S for e in episodes), default=0.0))
    ax.set_ylim(-0.03 * limit_s if top > 0.4 * limit_s else 0.0, min(1.08 * limit_s, max(1.3 * top, 5.0)))
    ax.set_title(
        f"{record['algo']}  MDP {record['mdp']}  seed {record['seed']} (limit {limit_s:.0f} s)", fontsize=9
    )
    ax.set_xlabel("experience time (s)")
    ax.set_ylabel("flight time (s)")


def plot_flight_time(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """Flight time vs experience per trial (report Figs 12/15/21); PILCO panels first."""
    runs = _learning_runs(records)[:MAX_PANELS]
    if not runs:
        return _empty(path, "no learning runs")
    cols = min(3, len(runs))
    rows = int(np.ceil(len(runs) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, record in zip(axes.flat, runs, strict=False):
        _flight_panel(ax, record)
    for ax in list(axes.flat)[len(runs) :]:
        ax.set_axis_off()
    axes.flat[0].legend(fontsize=7, loc="center right")
    fig.suptitle(
        "Flight time of the policy after each trial / checkpoint (arrow: first 600 s training flight)",
        fontsize=10,
    )
    return _save(fig, path)


def plot_return_vs_experience(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """Final return (mean ± std of the evaluation flights) vs experience to the first full flight (Fig 22).

    Runs that never flew a full flight are drawn hollow at the experience they used in total.
    """
    runs = [r for r in _learning_runs(records) if r.get("final_eval")]
    if not runs:
        return _empty(path, "no learning runs")
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    seen: set[str] = set()
    for record in runs:
        final = record["final_eval"]
        first = record.get("first_success")
        x = first["experience_s"] if first else record["total"]["experience_s"]
        color = _color(record["algo"])
        label = record["algo"] if record["algo"] not in seen else None
        seen.add(record["algo"])
        ax.errorbar(
            max(x, DT_S),
            -final["return_mean"],
            yerr=final["return_std"],
            fmt="o",
            color=color,
            mfc=color if first else "white",
            capsize=3,
            label=label,
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("experience time to the first 600 s flight (s); hollow: never, total shown")
    ax.set_ylabel("−final return (mean ± std of flights; lower is better)")
    ax.legend(fontsize=8)
    ax.set_title("Return vs experience (cf. report Fig. 22)", fontsize=10)
    return _save(fig, path)


def _weak_by_mdp(records: Sequence[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    return {r["mdp"]: r["final_eval"] for r in records if r["family"] == "weak" and r["status"] == "ok"}


def plot_learning_curves(records: Sequence[dict[str, Any]], mdp: int, path: Path) -> Path:
    """Evaluation return and flight time vs env steps (log axis) for every learner on ``mdp``."""
    runs = [r for r in _learning_runs(records) if r["mdp"] == mdp]
    weak = _weak_by_mdp(records).get(mdp)
    if not runs and weak is None:
        return _empty(path, f"no runs on MDP {mdp}")
    fig, (ax_r, ax_t) = plt.subplots(1, 2, figsize=(11, 4.2))
    seen: set[str] = set()
    limit_s = 0.0
    for record in runs:
        pts = [p for p in record["curve"] if p["env_steps"] > 0 and not p.get("final")]
        final = record["final_eval"]
        label = record["algo"] if record["algo"] not in seen else None
        seen.add(record["algo"])
        color = _color(record["algo"])
        steps = [p["env_steps"] for p in pts]
        ax_r.plot(steps, [-p["return_mean"] for p in pts], "-o", ms=3, color=color, label=label, lw=1.2)
        ax_t.plot(steps, [p["flight_time_mean_s"] for p in pts], "-o", ms=3, color=color, lw=1.2)
        if final and final["env_steps"] > 0:  # the final evaluation (``--eval-episodes`` flights) as a star
            ax_r.plot(final["env_steps"], -final["return_mean"], "*", ms=9, color=color)
            ax_t.plot(final["env_steps"], final["flight_time_mean_s"], "*", ms=9, color=color)
        limit_s = max(limit_s, record.get("flight_steps", 0) * DT_S)
    if weak is not None:
        ax_r.axhline(-weak["return_mean"], ls="--", color="k", lw=1, label="weak baseline")
        ax_t.axhline(weak["flight_time_mean_s"], ls="--", color="k", lw=1)
    for ax in (ax_r, ax_t):
        ax.set_xscale("log")
        ax.set_xlabel("real env steps (log)")
    ax_r.set_yscale("log")
    if limit_s > 0:
        ax_t.axhline(limit_s, ls=":", color="0.5", lw=0.8)
        ax_t.set_ylim(-0.03 * limit_s, 1.08 * limit_s)
    ax_r.set_ylabel("−eval return (log; star: final; lower is better)")
    ax_t.set_ylabel("evaluation flight time (s)")
    ax_r.legend(fontsize=8)
    fig.suptitle(f"Learning curves on MDP {mdp}", fontsize=10)
    return _save(fig, path)


def plot_pilco_flights(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """The flight of every trial of PILCO's records (``pilco.flight_log``): its length (s) against the real
    experience by the end of it (s, log axis); one panel per MDP, one line per seed, the 600 s limit
    dashed."""
    runs = [r for r in records if (r.get("pilco") or {}).get("flight_log")]
    if not runs:
        return _empty(path, "no PILCO flight logs")
    mdps = sorted({int(r["mdp"]) for r in runs})
    cols = min(5, len(mdps))
    rows = int(np.ceil(len(mdps) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.7 * rows), squeeze=False, sharey=True)
    limit_s = FLIGHT_STEPS * DT_S
    seeds = sorted({int(r["seed"]) for r in runs})
    styles = dict(zip(seeds, ("o-", "s--", "^:", "d-.", "v-"), strict=False))
    for ax, mdp in zip(axes.flat, mdps, strict=False):
        for record in sorted((r for r in runs if int(r["mdp"]) == mdp), key=lambda r: int(r["seed"])):
            flights = record["pilco"]["flight_log"]
            x = [max(f["timesteps"] * DT_S, DT_S) for f in flights]
            y = [f["length"] * DT_S for f in flights]
            ax.plot(x, y, styles.get(int(record["seed"]), "o-"), ms=3, lw=1, label=f"seed {record['seed']}")
        ax.axhline(limit_s, ls="--", color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_title(f"MDP {mdp}", fontsize=9)
        ax.set_xlabel("experience by the end of the trial (s)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("flight time (s)", fontsize=8)
    for ax in list(axes.flat)[len(mdps) :]:
        ax.set_axis_off()
    axes.flat[0].legend(fontsize=7, loc="center left")
    fig.suptitle(
        f"PILCO: the flight of every trial ({len(runs)} runs; dashed: the {limit_s:.0f} s limit)", fontsize=10
    )
    return _save(fig, path)


def make_all_plots(records: Sequence[dict[str, Any]], folder: Path) -> list[Path]:
    """Every figure of the suite into ``folder``; returns the paths."""
    folder = Path(folder)
    paths = [
        plot_flight_time(records, folder / "flight_time_vs_experience.png"),
        plot_return_vs_experience(records, folder / "return_vs_experience.png"),
    ]
    learned_mdps = sorted({r["mdp"] for r in _learning_runs(records)})
    for mdp in learned_mdps or sorted(_weak_by_mdp(records))[:1]:
        paths.append(plot_learning_curves(records, mdp, folder / f"learning_curves_mdp{mdp}.png"))
    return paths
