"""sb3_pilco: PILCO as a Stable-Baselines3 algorithm."""

from pathlib import Path

__version__ = (Path(__file__).parent / "version.txt").read_text().strip()

__all__ = ["__version__"]
