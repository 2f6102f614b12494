"""What `TextileCellEnv` measures once per step for its observation, reward and info: the
TCP pose, the pose errors to the stage goal, the nearest part and the cost terms."""

from __future__ import annotations

from typing import Any

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs.layout import Pose
from cfrs.envs.simulation import Simulation
from cfrs.rewards import CostModel


def support_of_goal(stage: str, last_leg: bool) -> tuple[str, ...]:
    """What the segment's goal is meant to touch, left out of d_min on the last leg.

    C holds the carried spool `place_clearance` (30 mm) above the platform, so measured
    to the platform the safety cost of Eq. 4 is 0.88 at the goal itself (0.98 at the
    former 10 mm) and the potential falls on the way down (F 0.3-0.57 at C, measured
    at 10 mm): the reward would pay to hover. A contact with the platform
    still ends the episode as a collision.
    """
    if stage == "transfer" and last_leg:
        return ("platform",)
    return ()


def measure(
    sim: Simulation, goal: Pose, costs: CostModel, ignored: tuple[str, ...]
) -> dict[str, Any]:
    """The TCP pose (pos, rot), the arm's angles (q), the nearest part (prox, d_min leaving
    out ``ignored``) and the cost terms towards ``goal`` (terms)."""
    pos, rot = sim.tcp_pose()
    q = sim.qpos_arm()
    e_pos = float(np.linalg.norm(goal.pos - pos))
    e_rot = float(kin.max_euler_error_deg(rot, goal.rot))
    prox = sim.min_distance(ignore=ignored)
    terms = costs(e_pos, e_rot, q, prox.distance)
    return {
        "pos": pos,
        "rot": rot,
        "q": q,
        "prox": prox,
        "ignored": ignored,
        "terms": terms,
    }
