"""Which run records ``docs/results.md`` reports, chosen by what the records hold, not by their file names.

* **A configuration** (:class:`Configuration`): PILCO's current defaults are the records of ``pilco-linear``
  whose constructor overrides are none but the thread count (``n_threads`` chooses threads, not what is
  learned; ``policy`` ``"MlpPolicy"`` or ``"LinearPolicy"``, the same class), on a 2009 training MDP with
  the default env, with the stop rule of the configuration (``max_trials``, ``extra_trials``), complete
  (status ``ok``), from a clean tree, made at a commit that has ``since`` in its history (the commit that
  made these the library's defaults; ``git merge-base --is-ancestor``). Their labels do not count: a label
  names a run, and the same settings ran under ``defaults`` and ``defaults_1thread``.
* **Plain rows**: the records of one suite algorithm without a label (the suite's own protocol).
* **One record per run** (:func:`one_per_run`): where a configuration has several records of one
  (task, seed), the report counts the earliest and lists the others as repeats: records without a start
  time first (those converted from ``pilco_learn/run/v1``, made before the suite runner), then by
  ``started_at``, then by run id.
* **The plan** (:data:`PLAN`): the runs the comparison is made of; one without a record reads "not run".
"""

from __future__ import annotations

import functools
import subprocess
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from benchmarks.suite.config import ALGOS, ALL_MDPS
from benchmarks.suite.records import REPO_ROOT

#: Statuses whose numbers a report counts: finished runs, and runs killed after a checkpoint.
USABLE = ("ok", "partial")
#: PILCO's policy names that are its linear policy (``"MlpPolicy"`` is an alias of ``LinearPolicy``).
LINEAR_POLICIES = ("MlpPolicy", "LinearPolicy")

Record = dict[str, Any]
#: ``descends(commit, ancestor)``: whether ``ancestor`` is in the history of ``commit``.
Descends = Callable[[str, str], bool]


@functools.lru_cache(maxsize=512)
def git_descends(commit: str, ancestor: str) -> bool:
    """Whether ``ancestor`` is ``commit`` or in its history, in this repository (``False`` when git cannot
    tell: an unknown commit, a shallow clone, no git)."""
    try:
        done = subprocess.run(
            ["git", "merge-base", "--is-ancestor", ancestor, commit],
            cwd=REPO_ROOT,
            capture_output=True,
            check=False,
        )
    except OSError:
        return False
    return done.returncode == 0


def _task_name(record: Mapping[str, Any]) -> str:
    task = record.get("task")
    if isinstance(task, Mapping) and task.get("name"):
        return str(task["name"])
    return f"mdp{record['mdp']}"


def run_of(record: Mapping[str, Any]) -> tuple[str, int]:
    """The run a record stands for: ``(task name, seed)``."""
    return _task_name(record), int(record["seed"])


def policy_of(record: Mapping[str, Any]) -> str | None:
    """The policy name a PILCO record ran (its ``pilco`` block, else its settings or spec)."""
    for source in (
        record.get("pilco"),
        record.get("settings"),
        (record.get("spec") or {}).get("extra_kwargs"),
    ):
        if isinstance(source, Mapping) and source.get("policy"):
            return str(source["policy"])
    return None


def overrides_of(record: Mapping[str, Any], ignored: Sequence[str] = ()) -> dict[str, Any]:
    """The constructor overrides of a record's spec (``extra_kwargs``), less the keys ``ignored``."""
    extra = (record.get("spec") or {}).get("extra_kwargs") or {}
    return {k: v for k, v in extra.items() if k not in ignored}


@dataclass(frozen=True)
class Configuration:
    """A set of records that the report treats as one learner (one row, one column of each table).

    :param name: the row name in the report.
    :param algo: the suite algorithm of its records.
    :param since: a commit: only records made at it or after it (it is in their commit's history).
    :param why: what happened at ``since`` (one line for the report).
    :param overrides: the constructor overrides its records have, beyond :attr:`free`.
    :param free: override keys that do not change what is learned (``n_threads``: threads only).
    :param max_trials: the stop rule: trials without a full flight before giving up.
    :param extra_trials: the stop rule: trials flown after the first full flight.
    """

    name: str
    algo: str
    since: str
    why: str
    overrides: dict[str, Any] = field(default_factory=dict)
    free: tuple[str, ...] = ("n_threads",)
    max_trials: int = 15
    extra_trials: int = 0

    def mismatches(self, record: Mapping[str, Any], descends: Descends | None = None) -> list[str]:
        """Why ``record`` is not of this configuration (empty: it is).

        :param descends: the history test (default :func:`git_descends`).
        """
        descends = descends or git_descends
        spec = record.get("spec") or {}
        git = record.get("git") or {}
        checks = (
            (record.get("algo") == self.algo, f"algorithm {record.get('algo')}"),
            (record.get("status") == "ok", f"status {record.get('status')}"),
            (_task_name(record) == f"mdp{record.get('mdp')}", "not a training MDP"),
            (not spec.get("env_kwargs"), "env kwargs"),
            (policy_of(record) in LINEAR_POLICIES, f"policy {policy_of(record)}"),
            (overrides_of(record, ("policy", *self.free)) == self.overrides, "other settings"),
            (
                (spec.get("max_trials"), spec.get("extra_trials")) == (self.max_trials, self.extra_trials),
                "another stop rule",
            ),
            (git.get("dirty") is False, "not from a clean tree"),
            (
                bool(git.get("commit")) and descends(str(git.get("commit")), self.since),
                f"before {self.since}",
            ),
        )
        return [why for ok, why in checks if not ok]

    def describe(self) -> str:
        """The selection rule in words, for the report."""
        free = ", ".join(f"`{k}`" for k in self.free)
        overrides = (
            "none" if not self.overrides else ", ".join(f"`{k}={v!r}`" for k, v in self.overrides.items())
        )
        return (
            f"`{self.algo}` records with the library defaults (overrides: {overrides}; {free} only chooses "
            f"threads and may differ), the stop rule of {self.max_trials} trials without a full flight and "
            f"{self.extra_trials} after it, on a 2009 training MDP, complete, from a clean tree, made at a "
            f"commit with `{self.since}` in its history ({self.why}); any label"
        )


#: PILCO's current defaults: the preconditioned search and the stall rule (10, 1e-3), since 52d84f1.
CURRENT_PILCO = Configuration(
    name="PILCO defaults",
    algo="pilco-linear",
    since="52d84f1",
    why="52d84f1 made the preconditioned policy search and the stall rule (10, 1e-3) the defaults",
)

#: The runs of the comparison (MDPs, seeds) per row: a planned run without a record reads "not run".
PLAN: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "weak": (ALL_MDPS, (0,)),
    CURRENT_PILCO.name: (ALL_MDPS, (0, 1, 2)),
    "sac-default": ((0,), (0,)),
    "sac-tuned": ((0,), (0, 1, 2)),
    "ppo-default": ((0,), (0,)),
    "ppo-tuned": ((0,), (0, 1, 2)),
}


@dataclass
class Group:
    """The records of one report row: one per run (:attr:`records`), the repeats of those runs, and the
    planned runs that have no record."""

    name: str
    algo: str
    records: list[Record]
    repeats: dict[str, list[Record]]
    missing: list[tuple[int, int]]

    @property
    def family(self) -> str:
        """The suite family of the row's algorithm."""
        return ALGOS[self.algo].family


def _age(record: Mapping[str, Any]) -> tuple[int, str, str]:
    started = record.get("started_at")
    return (0 if started is None else 1, str(started or ""), str(record["run_id"]))


def one_per_run(records: Sequence[Record]) -> tuple[list[Record], dict[str, list[Record]]]:
    """One record per (task, seed): the earliest (records without ``started_at`` first, then by it, then by
    run id); returns them sorted by MDP and seed, and the repeats of each by the kept record's run id."""
    by_run: dict[tuple[str, int], list[Record]] = defaultdict(list)
    for record in records:
        by_run[run_of(record)].append(record)
    kept, repeats = [], {}
    for runs in by_run.values():
        first, *others = sorted(runs, key=_age)
        kept.append(first)
        if others:
            repeats[str(first["run_id"])] = others
    kept.sort(key=lambda r: (int(r["mdp"]), _task_name(r), int(r["seed"])))
    return kept, repeats


def _missing(name: str, records: Sequence[Record]) -> list[tuple[int, int]]:
    mdps, seeds = PLAN.get(name, ((), ()))
    have = {(int(r["mdp"]), int(r["seed"])) for r in records if _task_name(r) == f"mdp{r['mdp']}"}
    return [(m, s) for m in mdps for s in seeds if (m, s) not in have]


def make_group(name: str, algo: str, records: Sequence[Record]) -> Group:
    """A :class:`Group` of ``records`` (several per run allowed) against the plan of ``name``."""
    kept, repeats = one_per_run(records)
    return Group(name=name, algo=algo, records=kept, repeats=repeats, missing=_missing(name, kept))


@dataclass
class Selection:
    """The report's records: its rows (:attr:`groups`, in the report's order), the PILCO records of other
    configurations (:attr:`history`), and the records of no row (:attr:`other`)."""

    groups: list[Group]
    history: list[Record]
    other: list[Record]
    configuration: Configuration
    descends: Descends | None = None

    def group(self, name: str) -> Group | None:
        """The row called ``name``."""
        return next((g for g in self.groups if g.name == name), None)


def select(
    records: Sequence[Record],
    configuration: Configuration = CURRENT_PILCO,
    descends: Descends | None = None,
) -> Selection:
    """Sort ``records`` into the report's rows.

    Rows: the weak baseline, ``configuration``, then one per other suite algorithm of :data:`PLAN` or with
    records (its unlabelled records). A PILCO record that is not of ``configuration``
    goes to :attr:`Selection.history`; records of no row (a labelled SAC run, an error) to
    :attr:`Selection.other`.

    :param descends: the history test of :meth:`Configuration.mismatches` (default :func:`git_descends`).
    """
    chosen, history, other = [], [], []
    plain: dict[str, list[Record]] = defaultdict(list)
    for record in records:
        if not configuration.mismatches(record, descends):
            chosen.append(record)
        elif record.get("family") == "pilco" and record.get("status") == "ok" and record.get("label"):
            history.append(record)
        elif not record.get("label") and record.get("status") in USABLE and record.get("algo") in ALGOS:
            plain[str(record["algo"])].append(record)
        else:
            other.append(record)
    groups = [
        make_group("weak", "weak", plain.pop("weak", [])),
        make_group(configuration.name, configuration.algo, chosen),
    ]
    for algo, spec in ALGOS.items():
        if spec.family != "weak" and (plain.get(algo) or algo in PLAN):
            groups.append(make_group(algo, algo, plain.get(algo, [])))
    return Selection(groups, history, other, configuration, descends)
