"""Running the example scripts as a user does: a subprocess in CI mode, failing with its output."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

#: the repository's ``examples/`` folder
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run_example(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``examples/<script> *args`` with ``CI=1`` in ``cwd``; fail with its output if it exits non-zero."""
    env = {**os.environ, "CI": "1", "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    cwd.mkdir(parents=True, exist_ok=True)
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, (
        f"{script} exited with {result.returncode}\n"
        f"--- stdout (end) ---\n{result.stdout[-3000:]}\n--- stderr (end) ---\n{result.stderr[-3000:]}"
    )
    return result
