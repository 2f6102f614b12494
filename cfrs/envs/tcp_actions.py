"""The TCP action modes of `TextileCellEnv`: how a tcp, tcp_task or tcp_leg action becomes the
joint-space step of the servo targets (pure NumPy on the arm's kinematics).

* tcp: the action is a normalised TCP twist, `joint_action_of_twist` maps it to joint deltas
  by damped least squares at the commanded pose (the servo target);
* tcp_task: a translation step and a bounded tool tilt about the goal orientation
  (`twist_of_task_action`), in the align phase optionally shortened to end at the goal
  (`clamp_at_goal`);
* tcp_leg: tcp_task with the step in the active leg's frame (`leg_frame`).

`TextileCellEnv.step` chains them for its mode; `task_action` is what a world-frame controller
sends. The env passes its own scales (`twist_scale`, `max_joint_step`, `max_task_tilt`) and its
commanded configuration (the servo target); nothing here holds state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cfrs.envs import kinematics as kin

__all__ = [
    "TASK_TILT",
    "clamp_at_goal",
    "joint_action_of_twist",
    "leg_frame",
    "task_action",
    "twist_of_task_action",
]

TASK_TILT = 0.04
"""Default largest tool tilt (rad, 2.3 deg) a tcp_task action commands about each axis away
from the goal orientation. The bound is per component, so a corner of the action cube tilts by
sqrt(3) x 2.3 = 3.97 deg, past the 3 deg success test; learned policies held 2.0-2.5 deg
(RESULTS.md item 34), and a ball bound would change every trained policy's dynamics. With
0.25 rad learners drove the tilt to its bound (benchmarks/RESULTS.md): a tilt costs little
shaping, and only the success bonus, which they had not yet found, depends on it."""


def leg_frame(direction: np.ndarray) -> np.ndarray:
    """Rotation (columns: the leg's axes in the world) whose x axis is `direction`.

    y is horizontal (world z x the leg, or for a near-vertical leg the leg x world x) and z
    completes the right-handed frame, so a horizontal leg keeps z up. A zero direction gives
    the world frame.
    """
    d = np.asarray(direction, dtype=float)
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        return np.eye(3)
    x = d / n
    side = np.cross([0.0, 0.0, 1.0], x) if abs(x[2]) < 0.95 else np.cross(x, [1.0, 0.0, 0.0])
    y = side / np.linalg.norm(side)
    return np.column_stack([x, y, np.cross(x, y)])


def task_action(step: np.ndarray, frame: np.ndarray | None = None) -> np.ndarray:
    """The tcp_task action (tcp_leg: give the leg's `frame`) that steps the TCP by `step`
    (world frame, in units of `max_tcp_step`, scaled as a whole into [-1, 1]) with zero
    tilt: it holds the goal orientation."""
    step = np.asarray(step, dtype=float)
    if frame is not None:
        step = frame.T @ step
    step = step / max(1.0, float(np.max(np.abs(step))))
    return np.concatenate([step, np.zeros(3)]).astype(np.float32)


def clamp_at_goal(
    action: np.ndarray, q_target: np.ndarray, goal_pos: np.ndarray, twist_scale: np.ndarray
) -> np.ndarray:
    """A world-frame tcp_task action whose TCP step is shortened, direction kept, to end
    no farther than the goal from the commanded pose (`q_target`): a full step then lands on
    it instead of passing it.

    Why: a deterministic actor near the goal dithers 1.5-3 cm off it in steps of 1-2 cm
    (benchmarks/RESULTS.md, the reach's fall after success); landing inside the 10 mm
    ball needs a step of the right length as well as the right direction. With the
    clamp, pointing at the goal is enough. It is a reparametrisation of the policy, not
    a controller: the goal vector is in the observation, so some unclamped policy acts
    the same; the step's direction is still the actor's alone.
    """
    step = action[:3] * twist_scale[:3]
    length = float(np.linalg.norm(step))
    commanded, _ = kin.forward(q_target)
    room = float(np.linalg.norm(np.asarray(goal_pos) - commanded))
    if length <= room:
        return action
    return np.concatenate([action[:3] * (room / length), action[3:]])


def twist_of_task_action(
    action: np.ndarray,
    q_target: np.ndarray,
    goal_rot: np.ndarray,
    max_task_tilt: float,
    twist_scale: np.ndarray,
) -> np.ndarray:
    """tcp_task: the normalised twist of a (translation step, tilt) action.

    The translation is a step as in tcp mode; the rotation part names the commanded
    tool orientation itself, `exp(action[3:] * max_task_tilt) R_goal`: zero holds the goal's
    orientation, and the tilt is bounded whatever the policy outputs. The commanded
    tool turns towards it by at most `max_tcp_rotation` a step.
    """
    _, rot_cmd = kin.forward(q_target)
    wanted = kin.rotation_exp(action[3:] * max_task_tilt) @ goal_rot
    turn = kin.rotation_log(wanted @ rot_cmd.T) / twist_scale[3:]
    turn /= max(1.0, float(np.max(np.abs(turn))))
    return np.concatenate([action[:3], turn])


def twist_of_step_action(
    action: np.ndarray,
    frame: np.ndarray | None,
    clamp: bool,
    q_target: np.ndarray,
    goal: Any,
    max_task_tilt: float,
    twist_scale: np.ndarray,
) -> np.ndarray:
    """The twist of a tcp_task / tcp_leg action: its step taken from ``frame`` into the world
    (tcp_leg; None: tcp_task), shortened to end at the ``goal`` (a `layout.Pose`) when
    ``clamp`` (`clamp_at_goal`), the tilt about the goal orientation
    (`twist_of_task_action`)."""
    if frame is not None:
        action = np.concatenate([frame @ action[:3], action[3:]])
    if clamp:
        action = clamp_at_goal(action, q_target, goal.pos, twist_scale)
    return twist_of_task_action(action, q_target, goal.rot, max_task_tilt, twist_scale)


def joint_action_of_twist(
    action: np.ndarray, q_target: np.ndarray, twist_scale: np.ndarray, max_joint_step: float
) -> np.ndarray:
    """The joint-space action that moves the commanded TCP by `action` x the twist scale.

    Damped least squares at the servo target `q_target` (the commanded pose, so gravity sag
    is not fed back twice), scaled down as a whole when a joint would exceed
    `max_joint_step`.
    """
    twist = action * twist_scale
    J = kin.jacobian(q_target)
    dq = np.linalg.solve(J.T @ J + 1e-4 * np.eye(6), J.T @ twist) / max_joint_step
    return dq / max(1.0, float(np.max(np.abs(dq))))
