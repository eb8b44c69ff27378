"""What ``make demo`` runs: PILCO learns to fly the helicopter on MDP 0 with a bounded budget.

It calls :func:`examples.fly_helicopter.main` with at most 10 trials; the model, a GIF of the final flight and
a JSON summary go to ``runs/demo/mdp0/``. With the ``CI`` environment variable set the budget is tiny.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fly_helicopter import Args, main  # noqa: E402


def demo() -> dict:
    """Fly PILCO on MDP 0 for at most 10 trials and return the summary of :func:`fly_helicopter.main`."""
    return main(Args(mdp=0, seed=0, max_trials=10, out_dir="runs/demo"))


if __name__ == "__main__":
    demo()
