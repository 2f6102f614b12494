import gymnasium as gym
import numpy as np
import pytest

import cfrs.envs  # noqa: F401
from cfrs.agents import ServoFinisher
from cfrs.agents.finisher import servo_action
from cfrs.envs import kinematics as kin
from cfrs.envs import tasks
from cfrs.envs.layout import Pose


def test_servo_step_reduces_the_pose_error():
    rng = np.random.default_rng(0)
    q = np.array([0.3, -1.4, 1.6, -1.8, -1.57, 0.2])
    for _ in range(10):
        qi = q + rng.uniform(-0.3, 0.3, 6)
        pos, rot = kin.forward(qi)
        goal_pos = pos + rng.uniform(-0.03, 0.03, 3)
        goal_rot = rot @ kin.rot_z(np.deg2rad(rng.uniform(-8, 8)))
        action = servo_action(qi, pos, rot, goal_pos, goal_rot, max_joint_step=0.05)
        assert action.shape == (6,) and np.all(np.abs(action) <= 1.0)
        new_pos, new_rot = kin.forward(qi + 0.05 * action)
        assert np.linalg.norm(goal_pos - new_pos) < np.linalg.norm(goal_pos - pos)
        assert kin.geodesic_angle_deg(new_rot, goal_rot) < kin.geodesic_angle_deg(rot, goal_rot)


@pytest.mark.parametrize(("seed", "action_mode"), [(0, "joint"), (1, "joint"), (0, "tcp")])
def test_servo_finishes_reach_from_30_mm(seed, action_mode):
    env = ServoFinisher(gym.make("cfrs/TextileReach-v0", action_mode=action_mode))
    env.reset(seed=seed)
    cell = env.unwrapped
    goal = cell.goal
    start = Pose(goal.pos + np.array([0.015, -0.015, 0.02]), goal.rot @ kin.rot_z(np.deg2rad(6)))
    q = tasks.configuration(start, cell.sim.qpos_arm())
    cell.sim.set_arm(q)
    cell._target = q.copy()  # test set-up: hold the new configuration
    _, reward, terminated, truncated, info = env.step(np.zeros(6, np.float32))
    assert info["finisher"]["steps"] <= 20
    assert terminated and not truncated
    assert info["is_success"] and not info["collision"]
    assert info["e_pos"] < 0.010 and info["e_rot"] < 3.0
    env.close()


def test_far_from_the_goal_the_agent_keeps_control():
    env = ServoFinisher(gym.make("cfrs/TextileReach-v0"))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6, np.float32))
    assert "finisher" not in info
    env.close()
