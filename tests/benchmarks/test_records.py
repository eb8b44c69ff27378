"""``benchmarks/suite/records.py``: the code key of a record and the skip rule of every benchmark.

Each test builds a small git repository of its own (``sb3_pilco/``, ``heli_gym/``, ``docs/``, a benchmark
script) and commits to it, so the key is checked against real git trees, not a mock.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from benchmarks.suite import records

SCRIPT = "benchmarks/bench.py"
SETTINGS = {"overrides": {"horizon": 2}, "max_flights": 3}


class Repo:
    """A throw-away git repository with the keyed layout."""

    def __init__(self, root: Path) -> None:
        self.root = root
        root.mkdir()
        self.git("init", "-q")
        self.write("sb3_pilco/gp.py", "K = 1\n")
        self.write("heli_gym/env.py", "STEPS = 6000\n")
        self.write("docs/notes.md", "notes\n")
        self.write(SCRIPT, "print('bench')\n")
        self.commit("start")

    def git(self, *args: str) -> str:
        env = {
            **os.environ,
            "GIT_AUTHOR_NAME": "t",
            "GIT_AUTHOR_EMAIL": "t@t",
            "GIT_COMMITTER_NAME": "t",
            "GIT_COMMITTER_EMAIL": "t@t",
            "GIT_CONFIG_GLOBAL": os.devnull,
            "GIT_CONFIG_NOSYSTEM": "1",
        }
        done = subprocess.run(
            ["git", *args], cwd=self.root, env=env, capture_output=True, text=True, check=True
        )
        return done.stdout.strip()

    def write(self, path: str, text: str) -> None:
        file = self.root / path
        file.parent.mkdir(parents=True, exist_ok=True)
        file.write_text(text)

    def commit(self, message: str) -> str:
        self.git("add", "-A")
        self.git("commit", "-q", "-m", message)
        return self.git("rev-parse", "HEAD")

    def key(self, **kwargs: Any) -> dict[str, Any]:
        return records.code_key(extra=(SCRIPT,), root=self.root, **kwargs)


@pytest.fixture
def repo(tmp_path: Path) -> Repo:
    return Repo(tmp_path / "repo")


def old_record(commit: str, **fields: Any) -> dict[str, Any]:
    """A record as the benchmarks wrote them before the code key: commit and dirty flag only."""
    return {"status": "complete", "commit": commit, "dirty": False, "settings": SETTINGS, **fields}


# ------------------------------------------------------------------------------------------------ code_key
def test_the_key_names_the_tree_of_every_path_and_one_hash(repo: Repo) -> None:
    key = repo.key()
    assert list(key["trees"]) == ["sb3_pilco", "heli_gym", SCRIPT]
    assert key["trees"]["sb3_pilco"] == repo.git("rev-parse", "HEAD:sb3_pilco")  # a directory: its tree
    assert key["trees"][SCRIPT] == repo.git("rev-parse", f"HEAD:{SCRIPT}")  # a file: its blob
    assert key["dirty"] is False and isinstance(key["hash"], str) and len(key["hash"]) == 20
    # the key of a path that the commit lacks says so, and differs from the key without that path
    missing = records.code_key(extra=(SCRIPT, "benchmarks/other.py"), root=repo.root)
    assert missing["trees"]["benchmarks/other.py"] is None and missing["hash"] != key["hash"]


def test_a_docs_only_commit_keeps_the_key_and_a_code_change_changes_it(repo: Repo) -> None:
    first = repo.key()
    repo.write("docs/notes.md", "more notes\n")
    repo.write("tests/test_x.py", "x = 1\n")
    repo.commit("docs and tests")
    assert repo.key() == first

    repo.write("sb3_pilco/gp.py", "K = 2\n")  # the maths
    repo.commit("maths")
    changed = repo.key()
    assert changed["hash"] != first["hash"] and changed["trees"]["heli_gym"] == first["trees"]["heli_gym"]

    repo.write(SCRIPT, "print('bench 2')\n")  # the benchmark's own file counts when it is keyed...
    repo.commit("bench")
    assert repo.key()["hash"] != changed["hash"]
    # ...and only then
    assert records.code_key(root=repo.root)["hash"] == records.code_key(rev="HEAD~1", root=repo.root)["hash"]


def test_the_key_of_an_old_commit_is_read_from_git(repo: Repo) -> None:
    start = repo.git("rev-parse", "HEAD")
    first = repo.key()
    repo.write("heli_gym/env.py", "STEPS = 6001\n")
    repo.commit("env")
    assert repo.key(rev=start) == first
    unknown = repo.key(rev="0" * 40)
    assert unknown["hash"] is None and unknown["dirty"] is None


@pytest.mark.parametrize(
    ("path", "text"),
    [("sb3_pilco/gp.py", "K = 3\n"), ("sb3_pilco/new.py", "new = 1\n"), (SCRIPT, "print('x')\n")],
    ids=["modified", "untracked", "benchmark file"],
)
def test_changes_under_a_keyed_path_make_the_key_dirty(repo: Repo, path: str, text: str) -> None:
    clean = repo.key()
    repo.write(path, text)
    dirty = repo.key()
    assert dirty["dirty"] is True
    assert dirty["trees"] == clean["trees"]  # the trees are HEAD's: they do not describe the work tree
    assert records.code_key(root=repo.root)["dirty"] is (path != SCRIPT)


def test_changes_outside_the_keyed_paths_leave_the_key_clean(repo: Repo) -> None:
    repo.write("docs/notes.md", "edited\n")
    repo.write("benchmarks/results/r.json", "{}\n")
    assert repo.key()["dirty"] is False


def test_outside_git_there_is_no_key(tmp_path: Path) -> None:
    key = records.code_key(root=tmp_path)
    assert key == {"trees": {}, "hash": None, "dirty": None}
    assert not records.is_current(old_record("abc"), key, {"settings": SETTINGS}, root=tmp_path)


# ------------------------------------------------------------------------------------------------ is_current
def test_an_old_record_is_current_while_its_code_trees_are_today_s(repo: Repo) -> None:
    made_at = repo.git("rev-parse", "HEAD")
    record = old_record(made_at)
    repo.write("docs/notes.md", "a docs commit after the run\n")
    repo.commit("docs")
    key = repo.key()
    assert records.is_current(record, key, {"settings": SETTINGS}, root=repo.root)

    repo.write("sb3_pilco/gp.py", "K = 5\n")
    repo.commit("maths")
    assert not records.is_current(record, repo.key(), {"settings": SETTINGS}, root=repo.root)


def test_settings_completeness_and_dirt_each_make_a_record_stale(repo: Repo) -> None:
    commit = repo.git("rev-parse", "HEAD")
    key = repo.key()
    same = {"settings": SETTINGS}
    assert records.is_current(old_record(commit), key, same, root=repo.root)
    other = {"settings": {**SETTINGS, "max_flights": 4}}
    assert not records.is_current(old_record(commit), key, other, root=repo.root)
    assert not records.is_current(old_record(commit, status="partial"), key, same, root=repo.root)
    assert not records.is_current(old_record(commit, dirty=True), key, same, root=repo.root)
    assert not records.is_current(old_record(commit, dirty=None), key, same, root=repo.root)
    assert not records.is_current(old_record("0" * 40), key, same, root=repo.root)  # not in the repo
    assert not records.is_current(None, key, same, root=repo.root)
    # against a dirty work tree nothing is current: its code is not the trees of the key
    repo.write("heli_gym/env.py", "STEPS = 1\n")
    assert not records.is_current(old_record(commit), repo.key(), same, root=repo.root)
    # completeness can be the benchmark's own rule (stress_pilco: a recorded run, failed or not)
    repo.write("heli_gym/env.py", "STEPS = 6000\n")  # as committed: clean again
    failed = {**old_record(commit), "status": None, "completed": False}
    assert not records.is_current(failed, key, same, root=repo.root)
    assert records.is_current(failed, key, same, complete=lambda r: "completed" in r, root=repo.root)


def test_a_stored_code_key_decides_without_the_commit(repo: Repo) -> None:
    key = repo.key()
    same = {"settings": SETTINGS}
    record = old_record("not-a-commit", code=key)  # e.g. a record from a commit that was rebased away
    assert records.is_current(record, key, same, root=repo.root)
    other = {**key, "hash": "0" * 20}
    assert not records.is_current(
        old_record(repo.git("rev-parse", "HEAD"), code=other), key, same, root=repo.root
    )
    # a record made from a tree with changes under the keyed paths is not current
    assert not records.is_current(old_record("x", code={**key, "dirty": True}), key, same, root=repo.root)
    # a record made from a tree with changes elsewhere (docs) is: its keyed paths were the commit's
    assert records.is_current({**record, "dirty": True}, key, same, root=repo.root)
    # a key over other paths (the benchmark keyed other files then) is not compared: the commit decides
    narrow = records.code_key(root=repo.root)
    assert records.is_current(
        old_record(repo.git("rev-parse", "HEAD"), code=narrow), key, same, root=repo.root
    )
    assert not records.is_current(old_record("not-a-commit", code=narrow), key, same, root=repo.root)


def test_suite_records_keep_the_commit_under_git(repo: Repo) -> None:
    commit = repo.git("rev-parse", "HEAD")
    record = {"status": "ok", "git": {"commit": commit, "dirty": False}, "spec": {"seed": 0}}
    key = repo.key()
    assert records.is_current(record, key, {"spec": {"seed": 0}}, root=repo.root)
    assert not records.is_current(record, key, {"spec": {"seed": 1}}, root=repo.root)
    dirty = {**record, "git": {"commit": commit, "dirty": True}}
    assert not records.is_current(dirty, key, {"spec": {"seed": 0}}, root=repo.root)
