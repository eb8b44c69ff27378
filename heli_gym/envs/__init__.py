"""Environments of :mod:`heli_gym`; registration is in :mod:`heli_gym` itself (``import heli_gym``)."""

from heli_gym.envs.heli_competition import HeliCompetitionEnv

__all__ = ["HeliCompetitionEnv"]
