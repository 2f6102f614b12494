"""`cfrs.rewards`: env quantities -> the paper's cost terms -> URS, UFRS or CFRS rewards."""

from cfrs.rewards.costs import (
    CostModel,
    CostParams,
    CostTerms,
    joint_range_cost,
    leg_position_scale,
    position_cost,
    safety_cost,
)
from cfrs.rewards.systems import REWARD_KINDS, URS_RANGE, Leg, RewardConfig, RewardSystem

__all__ = [
    "REWARD_KINDS",
    "URS_RANGE",
    "CostModel",
    "CostParams",
    "CostTerms",
    "Leg",
    "RewardConfig",
    "RewardSystem",
    "joint_range_cost",
    "leg_position_scale",
    "position_cost",
    "safety_cost",
]
