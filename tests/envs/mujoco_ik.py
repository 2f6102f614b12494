"""Damped-least-squares IK on MuJoCo's own kinematics: a test tool.

The cell never needs it (the planner and the env use the analytic UR5 IK of
`cfrs.envs.kinematics`); the tests use it to put the TCP at poses the analytic IK is checked
against, and to check MuJoCo's model against that IK. It was `Simulation.solve_ik`.
"""

from __future__ import annotations

from typing import NamedTuple
from weakref import WeakKeyDictionary

import mujoco
import numpy as np

from cfrs.envs.kinematics import rotation_log
from cfrs.envs.layout import TOOL_DOWN

_SCRATCH: WeakKeyDictionary = WeakKeyDictionary()


class IKResult(NamedTuple):
    """Result of `solve_ik`."""

    q: np.ndarray
    """Arm joint angles (6,), rad."""
    converged: bool
    pos_error: float
    """TCP position error (m)."""
    rot_error: float
    """TCP orientation error (rad, rotation angle)."""
    iterations: int


def scratch(sim) -> mujoco.MjData:
    """A scratch `MjData` of ``sim``'s model (the simulation's own state stays untouched)."""
    if sim not in _SCRATCH:
        _SCRATCH[sim] = mujoco.MjData(sim.model)
    return _SCRATCH[sim]


def solve_ik(
    sim,
    pos: np.ndarray,
    rot: np.ndarray = TOOL_DOWN,
    q0: np.ndarray | None = None,
    *,
    max_iter: int = 200,
    pos_tol: float = 1e-6,
    rot_tol: float = 1e-5,
    damping: float = 1e-3,
    max_step: float = 0.2,
) -> IKResult:
    """Damped-least-squares IK of the TCP pose on a scratch copy of ``sim``'s model, from
    ``q0`` (default: the current arm angles). Each iteration's joint step is scaled to at
    most ``max_step`` (rad); joint limits are enforced by clipping."""
    m, d = sim.model, scratch(sim)
    q = sim.qpos_arm() if q0 is None else np.array(q0, dtype=float)
    pos = np.asarray(pos, dtype=float)
    rot = np.asarray(rot, dtype=float)
    dofs = sim.arm_dof_adr
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    J = np.empty((6, 6))
    for it in range(1, max_iter + 1):
        d.qpos[sim.arm_qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        e_p = pos - d.site_xpos[sim.tcp_site]
        e_r = rotation_log(rot @ d.site_xmat[sim.tcp_site].reshape(3, 3).T)
        ep, er = float(np.linalg.norm(e_p)), float(np.linalg.norm(e_r))
        if ep < pos_tol and er < rot_tol:
            return IKResult(q, True, ep, er, it)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, sim.tcp_site)
        J[:3], J[3:] = jacp[:, dofs], jacr[:, dofs]
        e = np.concatenate([e_p, e_r])
        dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), e)
        step = float(np.max(np.abs(dq)))
        if step > max_step:
            dq *= max_step / step
        q = np.clip(q + dq, sim.joint_low, sim.joint_high)
    return IKResult(q, False, ep, er, max_iter)
