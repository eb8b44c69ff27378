"""``benchmarks/suite/convert.py``: ``pilco_learn/run/v1`` files to suite records, and back, losing nothing.

Only fake records and copies of the committed files in temporary folders are converted."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from benchmarks.suite import convert
from benchmarks.suite.config import RunSpec
from benchmarks.suite.records import REPO_ROOT, load_records
from benchmarks.suite.skip import run_key

COMMITTED_V1 = REPO_ROOT / "benchmarks" / "results" / "pilco_learn"


def test_every_committed_run_comes_back_from_its_copy_whole(tmp_path: Path) -> None:
    copies = [shutil.copy(path, tmp_path / path.name) for path in sorted(COMMITTED_V1.glob("*.json"))]
    assert copies, "no pilco_learn/run/v1 files to copy"
    for copy in map(Path, copies):
        runs = json.loads(copy.read_text())["runs"]
        records = convert.convert_file(copy)
        assert len(records) == len(runs)
        for record in records:
            key, run = convert.to_v1(record)
            assert record["source"]["file"] == copy.name and run == runs[key]
            assert record["schema"] == "heli_suite/run/v2" and record["family"] == "pilco"
            assert record["key"] == run_key(RunSpec.from_dict(record["spec"]))
            assert record["pilco"]["summary"] == runs[key]["summary"]  # as recorded, not recomputed


def old_run(**fields: object) -> dict[str, object]:
    flights = [
        {"length": 8.0, "return": -5.0, "timesteps": 108.0, "optimisation": 1.0, "trial": 1.0},
        {"length": 6000.0, "return": -9.0, "timesteps": 6108.0, "optimisation": 2.0, "trial": 2.0},
    ]
    summary = {"flights": 2, "first_full_flight": {"flights_to": 2, "wall_to_s": 9.0}}
    run = {
        "commit": "c0ffee",
        "dirty": False,
        "machine": {"cpu": "x"},
        "versions": {"torch": "2"},
        "task": {"name": "sampled2", "mdp": 0, "wind_params": [0.1] * 8},
        "seed": 3,
        "policy": "MlpPolicy",
        "settings": {"overrides": {"horizon": 40}, "max_flights": 12, "extra_trials": 5},
        "status": "complete",
        "wall_s": 11.5,
        "load_avg_before": [0.5, 0.4, 0.3],
        "load_avg_after": [2.0, 1.0, 1.0],
        "summary": summary,
        "flight_end_s": [1.0, 9.0],
        "flight_log": flights,
        "num_timesteps": 6108,
    }
    return {**run, **fields}


def test_a_fake_run_maps_to_the_suite_fields(tmp_path: Path) -> None:
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"schema": convert.V1_SCHEMA, "runs": {"wind/sampled2/seed3": old_run()}}))
    (record,) = convert.convert_file(path)
    assert record["run_id"] == "pilco-linear_wind_sampled2_seed3__old" and record["label"] == "wind"
    assert record["status"] == "ok" and record["stopped_because"] == "success"
    assert record["git"] == {"commit": "c0ffee", "dirty": False} and record["code"] is None
    assert record["task"] == {"name": "sampled2", "mdp": 0, "wind_params": [0.1] * 8}
    spec = RunSpec.from_dict(record["spec"])
    assert spec.extra_kwargs == {"horizon": 40} and (spec.max_trials, spec.extra_trials) == (12, 5)
    assert spec.wind_params == (0.1,) * 8 and spec.stop_on_success and spec.torch_threads == 0
    assert record["total"]["env_steps"] == 6108 and record["total"]["wall_s"] == 11.5
    assert record["total"]["trials"] == 2 and record["total"]["episodes"] is None
    assert record["first_success"]["trial"] == 2 and record["first_success"]["wall_s"] == 9.0
    assert record["source"] == {
        "schema": convert.V1_SCHEMA,
        "file": "old.json",
        "key": "wind/sampled2/seed3",
        "absent": ["code", "cpu_steal", "torch_threads", "kernel_workers"],
    }
    assert convert.to_v1(record) == ("wind/sampled2/seed3", old_run())


def test_the_cli_writes_records_and_leaves_existing_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    for name in ("a", "b"):  # the same key in two files: two records
        (tmp_path / f"{name}.json").write_text(
            json.dumps(
                {
                    "schema": convert.V1_SCHEMA,
                    "runs": {"d/mdp0/seed3": old_run(task={"name": "mdp0", "mdp": 0, "wind_params": None})},
                }
            )
        )
    out = tmp_path / "out"
    files = [str(tmp_path / "a.json"), str(tmp_path / "b.json")]
    assert convert.main([*files, "--out", str(out)]) == 0
    ids = [r["run_id"] for r in load_records([out])]
    assert ids == ["pilco-linear_d_mdp0_seed3__a", "pilco-linear_d_mdp0_seed3__b"]
    assert convert.main([*files, "--out", str(out)]) == 0
    assert "left alone" in capsys.readouterr().out
    bad = tmp_path / "suite.json"
    bad.write_text(json.dumps({"schema": "heli_suite/run/v2"}))
    with pytest.raises(ValueError, match="not a pilco_learn/run/v1"):
        convert.convert_file(bad)
