"""sb3_pilco: PILCO as a Stable-Baselines3 algorithm; the public names are those of ``sb3_pilco.pilco``."""

from pathlib import Path

from sb3_pilco import pilco
from sb3_pilco.pilco import *  # noqa: F403  (the algorithm, its policies and callbacks)

__version__ = (Path(__file__).parent / "version.txt").read_text().strip()

__all__ = [*pilco.__all__, "__version__"]
