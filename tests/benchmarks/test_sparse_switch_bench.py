"""``benchmarks/sparse_switch.py`` on the checkpoints of a tiny run: both models fitted as learn() does."""

from __future__ import annotations

import math

import pytest

from benchmarks import sparse_switch as bench
from sb3_pilco import PILCO, CheckpointEveryTrial
from tests.support.pilco_envs import pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("checkpoints")
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(n_inducing=10))
    model.learn(total_timesteps=95, callback=CheckpointEveryTrial(folder))
    assert model.n_trials >= 3
    return folder


def test_the_threshold_picks_the_model_and_the_rest_is_held_out(folder):
    exact = bench.run_case(folder, 3, 10**6, horizon=3, repeats=1, n_threads=2)
    sparse = bench.run_case(folder, 3, 5, horizon=3, repeats=1)
    n_seen = len(PILCO.load(folder / "pilco_2_trials.zip").dataset)
    n_all = max(len(PILCO.load(p).dataset) for p in folder.glob("pilco_*_trials.zip"))
    for record in (exact, sparse):
        assert record["N"] == n_seen and record["heldout_n"] == n_all - n_seen > 0
        assert all(math.isfinite(record[k]) for k in ("heldout_nlpd", "train_nlpd", "J", "J_grad_s", "fit_s"))
    assert exact["sparse_M"] is None and sparse["sparse_M"] == 10
    assert (exact["torch_threads"], exact["kernel_workers"]) == (1, 2)
    assert exact["J"] != sparse["J"]  # two different models of the same data
