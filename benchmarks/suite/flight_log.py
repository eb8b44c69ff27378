"""PILCO's flight log (``PILCO.flight_log``, one entry per trial) summarised: the first full flight and what
it took (trials, policy optimisations, experience, wall time and its phases), and the flights after it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from benchmarks.suite.config import DT_S
from sb3_pilco.pilco.callbacks import is_full_flight

#: The phases of a trial's wall time in ``PILCO.flight_log``: GP fits, policy optimisation, the real flight.
PHASES = ("model_fit_s", "policy_opt_s", "flight_s")


def first_full_trial(flights: Sequence[Mapping[str, float]], full_steps: int) -> int | None:
    """The trial (1-based) of the first full flight (:func:`is_full_flight`), ``None`` without one."""
    return next((i + 1 for i, f in enumerate(flights) if is_full_flight(f["length"], full_steps)), None)


def summarise(
    flights: Sequence[Mapping[str, float]], flight_end_s: Sequence[float], full_steps: int
) -> dict[str, Any]:
    """The figures of the data-efficiency issue, from the flight log.

    :param flights: ``PILCO.flight_log``.
    :param flight_end_s: the run's training wall time at the end of each trial.
    :param full_steps: the length of a full flight (``heli_gym.FULL_FLIGHT_STEPS``, or the env's
        ``max_steps``).
    :returns: ``{"flights": trials, "first_full_flight": None | {...}}``, and ``longest_flight`` without a
        full flight. ``first_full_flight``: ``flights_to`` (its trial), ``optimisations_to`` (policy
        optimisations up to it), ``experience_before_s`` (real experience before it), ``wall_to_s`` (wall
        time at its end), ``wall_by_phase_s`` (that time's :data:`PHASES` over the trials up to it),
        ``return`` (its return), ``best_return_then_5_more`` (the best full-flight return of it and the trials
        after it) and ``full_flights_after`` (whether each later trial was a full flight).
    """
    first = first_full_trial(flights, full_steps)
    out: dict[str, Any] = {"flights": len(flights), "first_full_flight": None}
    if first is None:
        out["longest_flight"] = max((f["length"] for f in flights), default=0)
        return out
    i = first - 1
    out["first_full_flight"] = {
        "flights_to": first,
        "optimisations_to": int(flights[i]["optimisation"]),
        "experience_before_s": (flights[i]["timesteps"] - flights[i]["length"]) * DT_S,
        "wall_to_s": flight_end_s[i],
        "wall_by_phase_s": {k: float(sum(f[k] for f in flights[:first])) for k in PHASES},
        "return": flights[i]["return"],
        "best_return_then_5_more": max(
            f["return"] for f in flights[i:] if is_full_flight(f["length"], full_steps)
        ),
        "full_flights_after": [is_full_flight(f["length"], full_steps) for f in flights[first:]],
    }
    return out
