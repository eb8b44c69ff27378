"""``PILCO.load`` that names a bad file: truncated, damaged, not a zip, or a model of another algorithm.

SB3's ``BaseAlgorithm.load`` trusts the file. A truncated zip can open as one of its own ``.pth`` members
(each is a zip written by ``torch.save``), and a foreign file fails deep inside SB3 or torch with an
``AssertionError``, ``KeyError``, ``AttributeError``, ``JSONDecodeError`` or ``UnpicklingError`` that says
nothing about the file. :func:`load` first reads the file's ``data`` part alone and checks that it describes
a PILCO model (its ``policy_class`` is a :class:`~sb3_pilco.pilco.policies.PILCOPolicy`, and the spaces are
there); any failure there is a ``ValueError`` that says what is wrong with the file. Then SB3 loads it: an
unreadable tensor member still becomes such a ``ValueError``, while errors about the arguments (an env
whose spaces do not match, a bad device) and :class:`~sb3_pilco.common.warnings.PILCONumericalError` pass
through unchanged.
"""

from __future__ import annotations

import io
import os
import pickle
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import json_to_data
from stable_baselines3.common.type_aliases import GymEnv

from sb3_pilco.common.warnings import PILCONumericalError
from sb3_pilco.pilco._compat import default_added_settings
from sb3_pilco.pilco.policies import PILCOPolicy

__all__ = ["load"]

#: What torch.load and zipfile raise on an unreadable tensor member of a file whose ``data`` part is fine.
_DAMAGED_MEMBER = (
    EOFError,
    IndexError,
    RuntimeError,
    pickle.UnpicklingError,
    struct.error,
    zipfile.BadZipFile,
    zlib.error,
)
_REQUIRED = ("policy_class", "observation_space", "action_space")


#: The open files that SB3's ``BaseAlgorithm.load`` reads (``save_util.open_path`` accepts these types and
#: paths as ``str`` or ``pathlib.Path``): ``open(path, "rb")``, ``open(path, "r+b")`` and ``io.BytesIO``.
OPEN_FILE_TYPES = (io.BufferedReader, io.BufferedRandom, io.BytesIO)
#: What ``PILCO.load`` takes: a path (any ``os.PathLike`` is passed on to SB3 as a ``pathlib.Path``) or one of
#: :data:`OPEN_FILE_TYPES`.
ModelFile = str | os.PathLike[str] | io.BufferedReader | io.BufferedRandom | io.BytesIO


def _open_zip(path: ModelFile) -> zipfile.ZipFile:
    """The zip at ``path`` (SB3's rule: ``path``, else ``path.zip``) or in an open buffered binary file."""
    if isinstance(path, OPEN_FILE_TYPES):
        return zipfile.ZipFile(path)
    candidate = Path(path)
    if not candidate.exists() and Path(f"{candidate}.zip").exists():
        candidate = Path(f"{candidate}.zip")
    return zipfile.ZipFile(candidate)


def check_model_file(path: ModelFile, custom_objects: dict[str, Any] | None = None) -> dict[str, Any]:
    """Raise a ``ValueError`` naming ``path`` unless its ``data`` part describes a PILCO model.

    :return: the ``data`` part (the saved attributes by name).

    :raises TypeError: if ``path`` is neither a path nor an open buffered binary file.
    :raises OSError: if the file cannot be opened (e.g. ``FileNotFoundError``).
    """
    if not isinstance(path, (str, os.PathLike, *OPEN_FILE_TYPES)):
        raise TypeError(
            "PILCO.load needs a path or an open buffered binary file (open(path, 'rb'), io.BytesIO), got "
            f"{type(path).__name__}"
        )
    what = f"{os.fspath(path)!r}" if isinstance(path, str | os.PathLike) else "the file"
    try:
        with _open_zip(path) as archive:
            text = archive.read("data").decode()
        data = json_to_data(text, custom_objects=custom_objects)
        if not isinstance(data, dict):
            raise TypeError(f"the data part is a {type(data).__name__}, not a mapping")
    except OSError:  # no such file, no permission: as SB3 would raise it
        raise
    except Exception as e:  # whatever a foreign or truncated file makes zipfile, json or cloudpickle raise
        raise ValueError(
            f"{what} is not a complete PILCO model zip (truncated, damaged or from another program): "
            f"{type(e).__name__}: {e}"
        ) from e
    finally:
        if isinstance(path, OPEN_FILE_TYPES) and path.seekable():
            path.seek(0)
    missing = [key for key in _REQUIRED if key not in data]
    if missing:
        raise ValueError(f"{what} is not a PILCO model zip: its data part has no {missing}")
    policy_class = data["policy_class"]
    if not (isinstance(policy_class, type) and issubclass(policy_class, PILCOPolicy)):
        found = getattr(policy_class, "__qualname__", None) or type(policy_class).__name__
        raise ValueError(
            f"{what} is not a PILCO model: its policy_class is {found}, not a PILCO policy "
            "(a file of another algorithm, or a damaged one)"
        )
    return data


def load(
    cls: type[BaseAlgorithm],
    path: Any,
    env: GymEnv | None = None,
    device: torch.device | str = "auto",
    custom_objects: dict[str, Any] | None = None,
    print_system_info: bool = False,
    force_reset: bool = True,
    **kwargs: Any,
) -> Any:
    """``BaseAlgorithm.load`` (same arguments), after :func:`check_model_file` (``PILCO.load``).

    A truncated, damaged or foreign file raises a ``ValueError`` that names it. A setting that neither the
    zip nor ``kwargs`` holds because it was added later gets the value that the code which wrote the zip
    used (:func:`~sb3_pilco.pilco._compat.default_added_settings`).

    :raises ValueError: for a file that is not a complete PILCO model zip, and as SB3 for a mismatching env.
    """
    saved = check_model_file(path, custom_objects)
    if isinstance(path, os.PathLike) and not isinstance(path, Path):
        path = Path(os.fspath(path))  # SB3 opens str and pathlib.Path only
    sb3_load = BaseAlgorithm.load.__func__  # type: ignore[attr-defined]
    try:
        model = sb3_load(cls, path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
    except PILCONumericalError:
        raise
    except _DAMAGED_MEMBER as e:
        raise ValueError(f"the PILCO model zip is damaged: {type(e).__name__}: {e}") from e
    default_added_settings(model, saved.keys() | kwargs.keys())  # a keyword of load() is set as given
    return model
