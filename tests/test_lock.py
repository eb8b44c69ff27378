"""The lock (``constraints.txt``) pins the whole environment that the Makefile builds, at one version.

``make install`` installs through ``pip -c constraints.txt``; a constraint only binds a package that is
asked for, so a new dependency (or a package pulled in by a new release) would install at whatever version
the index serves that day. These tests fail as soon as the project's ``.venv`` holds a distribution that the
lock does not pin, or holds it at another version, and when the lock no longer satisfies ``pyproject.toml``'s
ranges. The fix is ``make lock`` (``tools/make_lock.sh``), committed on its own.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import sys
import sysconfig
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.version import Version

# tomllib is in the standard library from Python 3.11, the version the lock was made with
tomllib = pytest.importorskip("tomllib", reason="reading pyproject.toml needs Python >= 3.11 (tomllib)")

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"
PYPROJECT = ROOT / "pyproject.toml"
MAKEFILE = ROOT / "Makefile"


def canonical(name: str) -> str:
    """PEP 503 normalised distribution name (``Farama_Notifications`` -> ``farama-notifications``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(text: str) -> dict[str, str]:
    """``{canonical name: version}`` of the ``name==version`` lines; comments and blank lines skipped.

    :raises ValueError: for a line that is not an exact pin, or a name pinned twice.
    """
    pins: dict[str, str] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)", line)
        if match is None:
            raise ValueError(f"constraints.txt:{number}: {raw!r} is not an exact pin name==version")
        name = canonical(match.group(1))
        if name in pins:
            raise ValueError(f"constraints.txt:{number}: {match.group(1)} is pinned twice")
        pins[name] = match.group(2)
    return pins


def matches(installed: str, pin: str) -> bool:
    """PEP 440 ``==pin``: equal versions; a pin without a local label also matches ``pin+label``."""
    return SpecifierSet(f"=={pin}").contains(Version(installed), prereleases=True)


def drift(installed: dict[str, list[str]], pins: dict[str, str]) -> list[str]:
    """One line per distribution where ``.venv`` and the lock disagree, both ways."""
    problems = []
    for name, versions in sorted(installed.items()):
        if len(versions) > 1:
            problems.append(f"{name}: installed more than once ({', '.join(sorted(versions))})")
        elif name not in pins:
            problems.append(f"{name}=={versions[0]}: installed but not in the lock")
        elif not matches(versions[0], pins[name]):
            problems.append(f"{name}: installed {versions[0]}, the lock pins {pins[name]}")
    problems += [
        f"{name}=={pins[name]}: in the lock but not installed" for name in sorted(set(pins) - set(installed))
    ]
    return problems


def project_name() -> str:
    return canonical(tomllib.loads(PYPROJECT.read_text())["project"]["name"])


def makefile_extras() -> list[str]:
    """The extras that ``make install`` installs (``EXTRAS := a,b,c``)."""
    match = re.search(r"^EXTRAS\s*:=\s*(\S+)", MAKEFILE.read_text(), re.MULTILINE)
    assert match is not None, "the Makefile names no EXTRAS"
    return match.group(1).split(",")


def installed_distributions() -> dict[str, list[str]]:
    """``{canonical name: [versions]}`` of the distributions in this interpreter's site-packages."""
    paths = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    found: dict[str, list[str]] = {}
    for dist in importlib.metadata.distributions(path=paths):
        name = dist.metadata["Name"]
        assert name, (
            f"a distribution in {paths} has no name: a broken dist-info ({getattr(dist, '_path', '?')})"
        )
        found.setdefault(canonical(name), []).append(dist.version)
    return found


def lock_python(text: str) -> str:
    """The ``X.Y`` of the lock's ``# Python: X.Y.Z`` line."""
    match = re.search(r"^# Python: (\d+\.\d+)\.", text, re.MULTILINE)
    assert match is not None, "the lock does not say which Python it was made with"
    return match.group(1)


# ----------------------------------------------------------------------------------------------- the parsing


def test_read_lock_normalises_names_and_rejects_what_is_not_a_pin():
    assert read_lock("# head\nFarama_Notifications==0.0.6\n\ntorch==2.13.0+cpu  # cpu\n") == {
        "farama-notifications": "0.0.6",
        "torch": "2.13.0+cpu",
    }
    with pytest.raises(ValueError, match="not an exact pin"):
        read_lock("numpy>=1.24\n")
    with pytest.raises(ValueError, match="pinned twice"):
        read_lock("numpy==2.0\nNumPy==2.1\n")


def test_drift_names_every_kind_of_mismatch():
    pins = {"numpy": "2.4.6", "torch": "2.13.0+cpu"}
    assert drift({"numpy": ["2.4.6"], "torch": ["2.13.0+cpu"]}, pins) == []
    assert drift({"numpy": ["2.4.7"], "torch": ["2.13.0+cpu"]}, pins) == [
        "numpy: installed 2.4.7, the lock pins 2.4.6"
    ]
    assert drift({"mypy": ["2.5.0"], **{k: [v] for k, v in pins.items()}}, pins) == [
        "mypy==2.5.0: installed but not in the lock"
    ]
    assert drift({"numpy": ["2.4.6", "1.26.4"]}, {"numpy": "2.4.6"}) == [
        "numpy: installed more than once (1.26.4, 2.4.6)"
    ]
    assert drift({"numpy": ["2.4.6"]}, pins) == ["torch==2.13.0+cpu: in the lock but not installed"]
    # a pin without a local label matches the local CPU build; one with a label needs that label
    assert drift({"torch": ["2.13.0+cpu"]}, {"torch": "2.13.0"}) == []
    assert drift({"torch": ["2.13.0"]}, {"torch": "2.13.0+cpu"}) == [
        "torch: installed 2.13.0, the lock pins 2.13.0+cpu"
    ]


# ------------------------------------------------------------------------------------------------- the lock


def test_lock_is_exact_pins_and_states_its_command():
    text = LOCK.read_text()
    pins = read_lock(text)
    assert "make lock" in "\n".join(text.splitlines()[:5]), "the lock states the command that made it"
    assert pins.get("torch") == "2.13.0", "torch stays at 2.13.0 (its CPU build is on disk), without a label"
    assert not [n for n in pins if n.startswith(("nvidia-", "triton"))], "the lock holds CUDA packages"
    for tool in ("pip", "setuptools", "wheel", "ruff", "mypy", "pytest", "hypothesis"):
        assert tool in pins, f"the lock does not pin {tool}"


def test_lock_satisfies_the_ranges_of_pyproject():
    """The project's ranges, and its build requirements (the Makefile builds it without isolation)."""
    pyproject = tomllib.loads(PYPROJECT.read_text())
    project = pyproject["project"]
    requirements = list(project["dependencies"]) + list(pyproject["build-system"]["requires"])
    for extra in makefile_extras():
        requirements += project["optional-dependencies"][extra]
    pins = read_lock(LOCK.read_text())
    for text in requirements:
        req = Requirement(text)
        name = canonical(req.name)
        assert name in pins, f"{req.name} (pyproject.toml) is not in the lock"
        assert req.specifier.contains(Version(pins[name]), prereleases=True), (
            f"the lock pins {req.name}=={pins[name]}, outside pyproject.toml's {req.specifier}"
        )


def test_the_project_venv_holds_exactly_the_lock():
    """Every distribution in the Makefile's ``.venv`` is pinned in the lock, at that version."""
    venv = (ROOT / ".venv").resolve()
    if Path(sys.prefix).resolve() != venv:
        message = f"runs in the Makefile's .venv ({venv}); this interpreter is {sys.prefix}"
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the tests in the lock's environment: {message}")
        pytest.skip(message)
    assert "{}.{}".format(*sys.version_info[:2]) == lock_python(LOCK.read_text()), (
        "the .venv's Python is not the lock's"
    )
    installed = installed_distributions()
    own = project_name()
    assert own in installed, f"{own} is not installed in {venv}"
    del installed[own]
    problems = drift(installed, read_lock(LOCK.read_text()))
    assert not problems, (
        "the .venv differs from the lock constraints.txt. An old .venv: rebuild it (make clean install). "
        "A pyproject.toml that asks for more: regenerate the lock (make lock) and commit it on its own.\n"
        + "\n".join(problems)
    )
