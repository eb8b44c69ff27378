"""Tasks as data: the training MDPs of 2009 and 2008 and a sampler of new generalized tasks (§7).

* :data:`MDPS_2009`: the 10 training MDPs of 2009, also those of the 2013/2014 distribution (§7.1), as 8 raw
  wind parameters ``(maxStr, hz, phase, center)`` north-south then east-west [SRC S1
  ``GenHeliParamData.java``; JAR].
* :data:`MDPS_2008`: the 10 training MDPs of 2008 (§7.2), as ``(w0, w1)`` of the static wind ``(5·w0, 5·w1)``
  [SRC S1c; JAR].
* :func:`sample_wind_params`: draws new raw parameters the way the organisers generated theirs (§7.3,
  ``GenParamSamples.py``).

:func:`wind_model` turns a version and raw parameters (or an MDP number) into a
:class:`~heli_gym.dynamics.wind.WindModel`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from heli_gym.dynamics.wind import WindModel

__all__ = [
    "MDPS_2008",
    "MDPS_2009",
    "NUM_TRAINING_MDPS",
    "VERSIONS",
    "mdp_wind_params",
    "sample_wind_params",
    "wind_model",
]

VERSIONS: tuple[str, ...] = ("2009", "2008", "none")
"""Wind versions: ``"2009"`` (= 2013/2014, sinusoidal), ``"2008"`` (static), ``"none"`` (no wind)."""

NUM_TRAINING_MDPS = 10

MDPS_2009: tuple[tuple[float, ...], ...] = (
    (0.693851, 0.115374, 0.669592, 0.588185, 0.853936, 0.252569, 0.757596, 0.367433),
    (0.720038, 0.635304, 0.044392, 0.648565, 0.132414, 0.259877, 0.086958, 0.813711),
    (0.724593, 0.666699, 0.311691, 0.786064, 0.600669, 0.021126, 0.236896, 0.562895),
    (0.607132, 0.442880, 0.360980, 0.167207, 0.081301, 0.742238, 0.002850, 0.550981),
    (0.949278, 0.276789, 0.115042, 0.270776, 0.268197, 0.861445, 0.942433, 0.971455),
    (0.550625, 0.867898, 0.916801, 0.643898, 0.211139, 0.425095, 0.758741, 0.897585),
    (0.116730, 0.373797, 0.113577, 0.766653, 0.428122, 0.021471, 0.995174, 0.281151),
    (0.680743, 0.024624, 0.224401, 0.606206, 0.739881, 0.397792, 0.043179, 0.897237),
    (0.397997, 0.791233, 0.736065, 0.738457, 0.989597, 0.169351, 0.532904, 0.149639),
    (0.187150, 0.631497, 0.268372, 0.896376, 0.190854, 0.726746, 0.766254, 0.929489),
)
"""2009 training MDPs 0..9 (§7.1): ``(NS maxStr, hz, phase, center, EW maxStr, hz, phase, center)``."""

MDPS_2008: tuple[tuple[float, float], ...] = (
    (-0.982730, 0.631781),
    (-0.045686, 0.579628),
    (-0.102530, -0.270641),
    (0.762356, 0.283768),
    (-0.489788, 0.569548),
    (0.999573, 0.149759),
    (0.887261, 0.382718),
    (-0.150035, -0.841268),
    (0.812929, 0.329428),
    (-0.431899, -0.645667),
)
"""2008 training MDPs 0..9 (§7.2): ``(w0, w1)``, static wind ``(5·w0, 5·w1)`` [m/s]."""

_NUM_RAW = {"2009": 8, "2008": 2, "none": 0}

# [SRC] §7.3 GenParamSamples.py "P1": mixture (weight, mean, std), one component picked per draw.
_P1_COMPONENTS = ((0.5, 0.0, 0.3), (0.25, -0.7, 0.1), (0.25, 0.8, 0.2))


def _check_version(version: str) -> str:
    """``version`` if valid, else a ValueError naming the allowed values."""
    if version not in VERSIONS:
        raise ValueError(f"version must be one of {list(VERSIONS)}, got {version!r}")
    return version


def mdp_wind_params(version: str, mdp: int) -> tuple[float, ...]:
    """Raw wind parameters of training MDP ``mdp`` of ``version``.

    :param version: ``"2009"``, ``"2008"`` or ``"none"``.
    :param mdp: 0..9.
    :return: 8 values (2009), 2 values (2008) or ``()`` (none).
    :raises ValueError: for an unknown version or an MDP outside 0..9.
    """
    _check_version(version)
    if (
        isinstance(mdp, bool)
        or not isinstance(mdp, int | np.integer)
        or not 0 <= int(mdp) < NUM_TRAINING_MDPS
    ):
        raise ValueError(f"mdp must be an integer in 0..{NUM_TRAINING_MDPS - 1}, got {mdp!r}")
    if version == "2009":
        return MDPS_2009[int(mdp)]
    if version == "2008":
        return MDPS_2008[int(mdp)]
    return ()


def wind_model(version: str, raw: Sequence[float] | None = None, *, mdp: int = 0) -> WindModel:
    """The wind of a task: explicit raw parameters, or those of a training MDP.

    :param version: ``"2009"`` (sinusoidal), ``"2008"`` (static) or ``"none"``.
    :param raw: raw parameters (8 for 2009, 2 for 2008, none for ``"none"``); ``None`` takes MDP ``mdp``'s.
    :param mdp: training MDP used when ``raw`` is None.
    :return: the wind model.
    :raises ValueError: for a bad version, MDP, parameter count or a non-finite parameter.
    """
    _check_version(version)
    if raw is None:
        values: tuple[float, ...] = mdp_wind_params(version, mdp)
    else:
        try:
            values = tuple(float(v) for v in np.asarray(raw, dtype=np.float64).reshape(-1))
        except (TypeError, ValueError) as e:
            raise ValueError(f"wind_params must be a sequence of numbers, got {raw!r}") from e
        if len(values) != _NUM_RAW[version]:
            raise ValueError(
                f"wind_params for version {version!r} must have {_NUM_RAW[version]} values "
                f"(2009: NS maxStr, hz, phase, center, EW maxStr, hz, phase, center; 2008: w0, w1; "
                f"none: no parameters), got {len(values)}"
            )
        if not np.all(np.isfinite(values)):
            raise ValueError(f"wind_params must be finite, got {values}")
    if version == "2009":
        return WindModel.from_2009(values)
    if version == "2008":
        return WindModel.from_2008(values[0], values[1])
    return WindModel.none()


def _sample_p1(rng: np.random.Generator) -> float:
    """One "P1" draw (§7.3): a mixture component, then redraws from it until the value lies in [−1, 1]."""
    weights = [c[0] for c in _P1_COMPONENTS]
    _, mean, std = _P1_COMPONENTS[int(rng.choice(len(_P1_COMPONENTS), p=weights))]
    while True:
        value = float(rng.normal(mean, std))
        if -1.0 <= value <= 1.0:
            return value


def sample_wind_params(rng: np.random.Generator, version: str = "2009") -> tuple[float, ...]:
    """Draw the raw wind parameters of a new generalized task, as the organisers did (§7.3).

    * 2009: the four north-south parameters are independent ``|P1|`` draws, the four east-west ones
      independent ``U(0, 1)`` draws.
    * 2008: ``w0 ~ P1`` (signed), ``w1 ~ U(−1, 1)``.

    "P1" picks one component of the mixture ½·N(0, 0.3²) + ¼·N(−0.7, 0.1²) + ¼·N(0.8, 0.2²) and redraws from
    it until the value lies in [−1, 1].

    :param rng: the generator to draw from (e.g. ``env.np_random``).
    :param version: ``"2009"`` or ``"2008"`` (``"none"`` gives ``()``).
    :return: raw parameters for :func:`wind_model` or the env's ``wind_params``.
    """
    _check_version(version)
    if version == "2009":
        north = tuple(abs(_sample_p1(rng)) for _ in range(4))
        east = tuple(float(v) for v in rng.uniform(0.0, 1.0, size=4))
        return north + east
    if version == "2008":
        return (_sample_p1(rng), float(rng.uniform(-1.0, 1.0)))
    return ()
