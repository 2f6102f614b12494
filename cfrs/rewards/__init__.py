"""`cfrs.rewards`: env quantities -> the paper's cost terms -> URS, UFRS or CFRS rewards."""

from cfrs.rewards.costs import (
    CostModel,
    CostParams,
    CostTerms,
    joint_range_cost,
    position_cost,
    safety_cost,
)
from cfrs.rewards.systems import REWARD_KINDS, RewardConfig, RewardSystem

__all__ = [
    "REWARD_KINDS",
    "CostModel",
    "CostParams",
    "CostTerms",
    "RewardConfig",
    "RewardSystem",
    "joint_range_cost",
    "position_cost",
    "safety_cost",
]
