"""`ServoFinisher`: near the goal, a Jacobian servo finishes the stage for the policy.

The paper's success test (10 mm and 3 degrees) asks for a precision that a policy trained
from images reaches slowly. This *optional* wrapper (``finisher="servo"`` in the training
config; off by default) hands control to a classical resolved-rate servo once the TCP is
within `radius` (50 mm) and `angle_deg` (10 degrees) of the current stage's goal. It reads the
privileged simulator state (joint angles, TCP pose, goal pose), which the policy does not see
in rgbd mode, so **results with it are a different method and are reported separately**:
runs record ``finisher`` in their config, folder name and ``eval.json``.

Mechanics: after an agent step that ends inside the zone, the wrapper runs servo steps
through the wrapped env (collision checks, success test, time limit and stage logic all
apply) until the stage ends (success, the next stage starting, collision, failure, time
limit), the TCP leaves the zone, or `max_steps` servo steps have run. All of that is one
agent step (a macro action, like the env's scripted grasp): the agent's transition is
(s, a, sum of the rewards, s_end, done), so the replay buffer never holds servo actions
labelled as the policy's. ``info["finisher"]`` gives the servo steps taken; at the end of an
episode ``info["episode_stats"]["servo_steps"]`` (when `EpisodeStats` is inside) their total.

Servo law (damped least squares, world frame, `cfrs.envs.kinematics.jacobian`):

    e = [p_goal - p; log(R_goal R^T)],   dq = J^T (J J^T + lambda^2 I)^-1 (gain * e),
    action = clip(dq / max_joint_step, -1, 1)

With gain 0.5 the error shrinks by about half per env step until the per-joint step limit
(0.05 rad) or the position servo's lag binds; from 50 mm it needs ~10-20 steps.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from cfrs.envs import kinematics as kin

FINISHER_RADIUS = 0.05
"""Hand-over distance of the TCP to the goal (m)."""
FINISHER_ANGLE_DEG = 10.0
"""Hand-over largest Euler-angle error (degrees)."""


def servo_action(
    q: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    goal_pos: np.ndarray,
    goal_rot: np.ndarray,
    max_joint_step: float,
    gain: float = 0.5,
    damping: float = 0.01,
) -> np.ndarray:
    """Normalised joint action that moves the TCP pose (pos, rot) towards the goal."""
    error = np.concatenate([goal_pos - pos, kin.rotation_log(goal_rot @ rot.T)])
    J = kin.jacobian(q)
    dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), gain * error)
    return np.clip(dq / max_joint_step, -1.0, 1.0).astype(np.float32)


class ServoFinisher(gym.Wrapper):
    """Within `radius` and `angle_deg` of the goal, a Jacobian servo takes over (see module).

    Wrap it outside the `TimeLimit` (and outside `EpisodeStats`) of a `TextileCellEnv`.
    """

    def __init__(
        self,
        env: gym.Env,
        radius: float = FINISHER_RADIUS,
        angle_deg: float = FINISHER_ANGLE_DEG,
        gain: float = 0.5,
        max_steps: int = 100,
    ):
        super().__init__(env)
        if radius <= 0 or angle_deg <= 0 or gain <= 0 or max_steps < 1:
            raise ValueError("ServoFinisher: radius, angle_deg, gain and max_steps must be > 0")
        self.radius, self.angle_deg = float(radius), float(angle_deg)
        self.gain, self.max_steps = float(gain), int(max_steps)
        self._episode_servo_steps = 0

    def in_zone(self, info: dict[str, Any]) -> bool:
        return info["e_pos"] < self.radius and info["e_rot"] < self.angle_deg

    def action(self) -> np.ndarray:
        """The servo's action for the current (privileged) state, in the env's action mode.

        With ``action_mode="tcp"`` the action is the TCP twist itself (gain x the pose error,
        in units of the twist scale); the env's own Jacobian step then does the rest.
        """
        cell = self.env.unwrapped
        pos, rot = cell.sim.tcp_pose()
        from cfrs.envs.cell_env import TCP_STEP_MODES

        mode = getattr(cell, "action_mode", "joint")
        if mode in TCP_STEP_MODES:  # the TCP step; the action holds the orientation
            return cell.task_action(self.gain * (cell.goal.pos - pos) / cell.twist_scale[:3])
        if mode == "tcp":
            error = np.concatenate([cell.goal.pos - pos, kin.rotation_log(cell.goal.rot @ rot.T)])
            return np.clip(self.gain * error / cell.twist_scale, -1.0, 1.0).astype(np.float32)
        return servo_action(
            cell.sim.qpos_arm(),
            pos,
            rot,
            cell.goal.pos,
            cell.goal.rot,
            cell.max_joint_step,
            self.gain,
        )

    def reset(self, **kwargs):
        self._episode_servo_steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        steps = 0
        if not (terminated or truncated) and self.in_zone(info):
            stage = info["stage"]
            while steps < self.max_steps:
                obs, r, terminated, truncated, info = self.env.step(self.action())
                reward += r
                steps += 1
                if terminated or truncated or info["stage"] != stage or not self.in_zone(info):
                    break
            info = {**info, "finisher": {"steps": steps}}
        self._episode_servo_steps += steps
        if "episode_stats" in info:
            info["episode_stats"] = {
                **info["episode_stats"],
                "servo_steps": self._episode_servo_steps,
            }
        return obs, reward, terminated, truncated, info
