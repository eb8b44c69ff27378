"""The process's memory, as PILCO records it after every trial (``flight_log`` ``rss_mb``, ``time/rss_mb``).

:func:`resident_mb` reads the *current* resident set size, so a record over many trials shows whether memory
grows with them (nrontsis/PILCO#39); a peak (``ru_maxrss``) could not show it falling back.
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["resident_mb"]

_MIB = 2**20


def resident_mb() -> float:
    """The resident set size of this process now, in MiB (2**20 bytes).

    Read from ``/proc/self/statm`` (its second field, resident pages, times the page size) on Linux; elsewhere
    from ``psutil`` when it happens to be installed (it is not a dependency). Without either, it is
    ``resource.getrusage``'s ``ru_maxrss``: then the **peak** resident size so far, which never falls; and NaN
    where there is not even that (Windows without psutil).
    """
    try:
        resident_pages = int(Path("/proc/self/statm").read_text().split()[1])
        return resident_pages * os.sysconf("SC_PAGE_SIZE") / _MIB
    except (OSError, ValueError, IndexError):
        pass
    psutil = _optional_module("psutil")
    if psutil is not None:
        return float(psutil.Process().memory_info().rss) / _MIB
    return _peak_mb()


def _peak_mb() -> float:
    """The peak resident size so far in MiB (``ru_maxrss``: bytes on macOS, KiB elsewhere); NaN: unknown."""
    resource = _optional_module("resource")  # POSIX only
    if resource is None:
        return float("nan")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return float(peak) / (_MIB if sys.platform == "darwin" else 1024)


def _optional_module(name: str) -> ModuleType | None:
    """The module ``name``, or None where it does not import (psutil not installed, resource on Windows)."""
    try:
        return importlib.import_module(name)
    except ImportError:
        return None
