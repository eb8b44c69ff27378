"""A stand-in for ``benchmarks.suite.records.code_key`` in the benchmarks' resume tests.

The real key reads the checkout's git trees, and a developer's work tree is dirty while they edit, which would
make every record stale; the resume tests choose the hash themselves and change it to check that other code
runs again.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from benchmarks.suite.records import CODE_PATHS

__all__ = ["fake_code_key"]


def fake_code_key(hash_: str) -> Callable[..., dict[str, Any]]:
    """A ``code_key`` whose keys are clean and have the combined hash ``hash_``, over the paths asked for."""

    def code_key(
        paths: tuple[str, ...] = CODE_PATHS, extra: tuple[str, ...] = (), **_: Any
    ) -> dict[str, Any]:
        return {"trees": dict.fromkeys([*paths, *extra], "tree"), "hash": hash_, "dirty": False}

    return code_key
