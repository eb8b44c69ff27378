"""Tasks of ``heli_gym``: the training MDPs, the task sampler (§7) and the reward (§6)."""

from heli_gym.tasks.mdps import MDPS_2008, MDPS_2009, VERSIONS, sample_wind_params, wind_model
from heli_gym.tasks.reward import REWARD_TERMS, reward_from_state

__all__ = [
    "MDPS_2008",
    "MDPS_2009",
    "REWARD_TERMS",
    "VERSIONS",
    "reward_from_state",
    "sample_wind_params",
    "wind_model",
]
