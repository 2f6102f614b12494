"""The task in segments (Section 4): goals, start states, and the scripted grasp and placement.

Segments
    ``reach`` (1)     A -> B: from near the start A to the pre-grasp pose B above the spool.
    ``transfer`` (2)  B -> C: carrying the spool, to the placement pose C above Region 2.
    ``return`` (3)    C -> A: after the placement (claws withdrawn), back to A.
    ``full`` (0)      reach, grasp, transfer, place, return in one episode.

Skills (run in the physics, not by the policy)
    Both start by removing the hand-over offset (up to the success test's 10 mm / 3 deg):
    the measured TCP is moved onto B (or C), tool down, in 1 mm steps.
    grasp: from B descend vertically 0.20 m until the TCP is at the spool's centre (the claws
    0.10 m inside the core), expand the claws, weld the spool to the claw (an equality
    constraint that engages only when `Simulation.grasp_check` finds the claws inside the core),
    lift back to B. place: from C lower the spool by its clearance onto the platform, release
    the weld, retract the claws, lift `RETREAT_HEIGHT` so the claws leave the core. Every
    failure (an unreachable pose, a contact on the way, the claws not in the core) is returned
    with its reason; the env ends the episode and reports it.

Every configuration is on one IK branch (`REFERENCE_BRANCH`), the one the arm reaches A, B and
C in without touching the beam, and starts from `HOME_Q`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs import simulation
from cfrs.envs.layout import TOOL_DOWN, Layout, Pose
from cfrs.envs.planner import cartesian_path
from cfrs.envs.simulation import CLAW_CLOSED, CLAW_OPEN, Simulation

SEGMENTS: tuple[str, ...] = ("full", "reach", "transfer", "return")
"""Segment names by the paper's numbering: 0 is the full task, 1-3 its segments."""
STAGES: tuple[str, ...] = ("reach", "transfer", "return")
"""The stages a full episode goes through."""

REFERENCE_BRANCH = 2
"""IK branch of every configuration (kinematics.IK_BRANCHES: shoulder +, wrist -, elbow +)."""
HOME_Q = np.asarray(simulation.HOME_Q) + np.array([2 * math.pi, 0, 0, 0, 0, 0])
"""Reference configuration at A: `simulation.HOME_Q` with the pan turned by one turn into
[0, 2 pi], so that A (pan ~3.4), B (~1.9) and C (~4.2) are reached the short way round."""
HOME_Q.setflags(write=False)

SAFE_LOW = np.array([0.0, -math.pi, 0.2, -2 * math.pi + 0.3, -math.pi + 0.2, -2 * math.pi + 0.3])
SAFE_HIGH = np.array([2 * math.pi, 0.0, math.pi - 0.1, 2 * math.pi - 0.3, -0.2, 2 * math.pi - 0.3])
"""Safe motion range of Eq. 3 [theta_min, theta_max] per joint (rad): inside the hardware
limits, the elbow away from the stretched-arm singularity (q3 = 0) and the wrist away from its
singularity (q5 = 0), on the reference branch; shoulder lift keeps the upper arm above the
shoulder; the pan stays within one turn."""
SAFE_LOW.setflags(write=False)
SAFE_HIGH.setflags(write=False)

RETREAT_HEIGHT = 0.20
"""How far the TCP rises after the placement (claws fully out of the core, 0.10 m spare)."""
PLACE_DROP = 0.003
"""Height (m) from which the placement releases the spool onto the platform."""
CLAW_STEPS = 10
"""Control steps over which the claw target ramps open or closed."""
MAX_ALIGN_OFFSET = 0.015
"""Largest hand-over offset (m) the skills' alignment removes: the 10 mm success radius and
a margin; further off, the skill was not handed a reached goal and fails."""
SKILL_STEP_M = 0.004
"""TCP advance per control step during the scripted skills (m; 0.1 m/s at 25 Hz)."""
REST_SPEED = 0.01
"""Largest joint speed (rad/s) at which the arm counts as at rest before an alignment."""
MAX_REST_STEPS = 20
"""Most control steps an alignment waits for the arm to come to rest."""


class SkillResult(NamedTuple):
    ok: bool
    reason: str
    steps: int
    """Control steps the skill took (not counted against the episode's step limit)."""


def configuration(pose: Pose, q_ref: np.ndarray | None = None) -> np.ndarray:
    """Joint angles of a TCP pose on the reference branch, nearest `q_ref` (default HOME_Q).

    Raises `kinematics.UnreachableError` naming the pose when it cannot be reached.
    """
    q_ref = HOME_Q if q_ref is None else q_ref
    q = kin.ik_nearest(pose.pos, pose.rot, q_ref, branches={REFERENCE_BRANCH})
    if q is None:
        raise kin.UnreachableError(f"TCP pose at {np.round(pose.pos, 3).tolist()} is unreachable")
    return q


def goal_pose(layout: Layout, stage: str) -> Pose:
    """The target TCP pose of a stage."""
    if stage == "reach":
        return layout.pregrasp_pose()
    if stage == "transfer":
        return layout.place_pose()
    if stage == "return":
        return layout.start_pose()
    raise ValueError(f"unknown stage {stage!r}; one of {list(STAGES)}")


def retreat_pose(layout: Layout) -> Pose:
    """Where the TCP is after the placement: `RETREAT_HEIGHT` above C, tool down."""
    c = layout.place_pose()
    return Pose(c.pos + np.array([0.0, 0.0, RETREAT_HEIGHT - layout.spec.place_clearance]), c.rot)


def start_state(sim: Simulation, layout: Layout, stage: str) -> None:
    """Reset the simulation to where a stage begins (arm at rest, spool where it belongs)."""
    if stage == "reach":
        sim.reset(layout, configuration(layout.start_pose()))
    elif stage == "transfer":
        # Grasped spool at B: the TCP at the spool's centre, spool welded to the claw.
        sim.reset(layout, configuration(layout.pregrasp_pose()), claw=CLAW_OPEN, grasped=True)
    elif stage == "return":
        # Spool standing on the platform at C, claws withdrawn above it.
        sim.reset(layout, configuration(retreat_pose(layout)))
        s = layout.spec
        sim.set_spool_pose(np.array([*layout.place_xy, s.platform_z + 0.5 * s.spool_height]))
    else:
        raise ValueError(f"unknown stage {stage!r}; one of {list(STAGES)}")


def _follow(sim: Simulation, path: np.ndarray, n_substeps: int, claw: float) -> SkillResult:
    for k, q in enumerate(path):
        status = sim.step(q, n_substeps, claw=claw)
        if status.unstable:
            return SkillResult(False, f"physics unstable: {status.reason}", k + 1)
        report = sim.collisions()
        if report.in_collision:
            return SkillResult(False, f"contact {report.pairs[0]}", k + 1)
    return SkillResult(True, "", len(path))


def _vertical(sim: Simulation, dz: float) -> np.ndarray:
    """Servo targets moving the commanded TCP straight up or down by dz (m).

    The path starts from the commanded configuration, not the measured one: the servos hold a
    small steady offset under load, and starting from the measured pose would add it again.
    """
    q_cmd = sim.data.ctrl[sim.arm_actuators].copy()
    pos, _ = kin.forward(q_cmd)
    return cartesian_path(q_cmd, pos + np.array([0.0, 0.0, dz]), TOOL_DOWN, SKILL_STEP_M)


def _settle(sim: Simulation, n_substeps: int, claw: float, steps: int = 5) -> SkillResult:
    q = sim.data.ctrl[sim.arm_actuators].copy()
    return _follow(sim, np.repeat(q[None], steps, axis=0), n_substeps, claw)


def _move_claw(sim: Simulation, n_substeps: int, claw: float, steps: int = CLAW_STEPS):
    """Ramp the claw target over `steps` control steps (a jump overshoots), then settle."""
    q = sim.data.ctrl[sim.arm_actuators].copy()
    start = float(sim.data.ctrl[sim.claw_actuator[0]])
    for k, c in enumerate(np.linspace(start, claw, steps + 1)[1:]):
        result = _follow(sim, q[None], n_substeps, float(c))
        if not result.ok:
            return SkillResult(False, result.reason, k + 1)
    result = _settle(sim, n_substeps, claw)
    return SkillResult(result.ok, result.reason, steps + result.steps)


def _vertical_move(sim: Simulation, dz: float, n_substeps: int, claw: float) -> SkillResult:
    """Move the commanded TCP straight up or down by dz; an unreachable line is a failure."""
    try:
        path = _vertical(sim, dz)
    except kin.UnreachableError as exc:
        return SkillResult(False, f"unreachable: {exc}", 0)
    return _follow(sim, path, n_substeps, claw)


def _align(sim: Simulation, target: np.ndarray, n_substeps: int, claw: float) -> SkillResult:
    """Bring the measured TCP onto `target`, tool down, before a vertical move.

    The env hands over within 10 mm / 3 deg of B or C; the claws clear the 60 mm core by a
    few millimetres only, so the skill first removes that offset (a short Cartesian move of
    the commanded pose by the measured error, which cancels the servos' steady sag) and
    then descends along the spool axis.

    The arm is first held until it is at rest: a policy hands over while still moving (up
    to 0.19 rad/s at B), and an offset measured then is not the steady sag. The cluttered
    full task's grasp failed on 20 of 200 hand-overs from a moving arm, all of which this
    wait mends (benchmarks/RESULTS.md).
    """
    rest = _come_to_rest(sim, n_substeps, claw)
    if not rest.ok:
        return rest
    q_cmd = sim.data.ctrl[sim.arm_actuators].copy()
    p_cmd, _ = kin.forward(q_cmd)
    p_meas, _ = sim.tcp_pose()
    offset = float(np.linalg.norm(np.asarray(target) - p_meas))
    if offset > MAX_ALIGN_OFFSET:
        return SkillResult(False, f"{offset * 1000:.0f} mm from the pose above the spool's axis", 0)
    try:
        path = cartesian_path(q_cmd, p_cmd + (np.asarray(target) - p_meas), TOOL_DOWN, 0.001)
    except kin.UnreachableError as exc:
        return SkillResult(False, f"unreachable: {exc}", 0)
    result = _follow(sim, path, n_substeps, claw)
    if not result.ok:
        return SkillResult(False, result.reason, rest.steps + result.steps)
    settle = _settle(sim, n_substeps, claw)
    return SkillResult(settle.ok, settle.reason, rest.steps + result.steps + settle.steps)


def _come_to_rest(sim: Simulation, n_substeps: int, claw: float) -> SkillResult:
    """Hold the commanded pose until every joint is slower than `REST_SPEED` (at most
    `MAX_REST_STEPS` control steps; an arm still moving then is aligned as it is)."""
    steps = 0
    while steps < MAX_REST_STEPS and np.abs(sim.data.qvel[sim.arm_dof_adr]).max() > REST_SPEED:
        result = _settle(sim, n_substeps, claw, steps=1)
        steps += 1
        if not result.ok:
            return SkillResult(False, result.reason, steps)
    return SkillResult(True, "", steps)


def _weld(result) -> SkillResult:
    """A `GraspResult` (attach or release: no physics steps) as a skill step."""
    return SkillResult(result.ok, result.reason, 0)


def _sequence(steps: list[tuple[str, Callable[[], SkillResult]]]) -> SkillResult:
    """Run skill steps in order; the first failure ends the skill, named by its step."""
    total = 0
    for label, step in steps:
        result = step()
        total += result.steps
        if not result.ok:
            return SkillResult(False, f"{label}: {result.reason}", total)
    return SkillResult(True, "", total)


def grasp(sim: Simulation, layout: Layout, n_substeps: int) -> SkillResult:
    """Descend into the core, expand, attach, lift back to B (see module docstring)."""
    depth = layout.spec.pregrasp_height + layout.spec.grasp_depth
    b = layout.pregrasp_pose().pos
    return _sequence([
        ("grasp alignment", lambda: _align(sim, b, n_substeps, CLAW_CLOSED)),
        ("grasp descent", lambda: _vertical_move(sim, -depth, n_substeps, CLAW_CLOSED)),
        ("grasp", lambda: _move_claw(sim, n_substeps, CLAW_OPEN)),
        ("grasp", lambda: _weld(sim.attach_spool())),
        ("grasp lift", lambda: _vertical_move(sim, depth, n_substeps, CLAW_OPEN)),
    ])  # fmt: skip


def place(sim: Simulation, layout: Layout, n_substeps: int) -> SkillResult:
    """Lower to just above the platform, close the claws while the weld still holds the spool
    centred, release, retract, lift clear of the core. The descent stops `PLACE_DROP` short of
    contact: the spool then settles onto the platform."""
    lower = layout.spec.place_clearance - PLACE_DROP
    c = layout.place_pose().pos
    return _sequence([
        ("placement alignment", lambda: _align(sim, c, n_substeps, CLAW_OPEN)),
        ("placement", lambda: _vertical_move(sim, -lower, n_substeps, CLAW_OPEN)),
        ("release", lambda: _move_claw(sim, n_substeps, CLAW_CLOSED)),
        ("placement", lambda: _weld(sim.release_spool())),
        ("release", lambda: _settle(sim, n_substeps, CLAW_CLOSED)),
        ("retreat", lambda: _vertical_move(sim, RETREAT_HEIGHT, n_substeps, CLAW_CLOSED)),
    ])  # fmt: skip


def hand_over(
    sim: Simulation, layout: Layout, stage: str, n_substeps: int, info: dict[str, Any]
) -> bool:
    """The skill that ends a reached stage before the next (`grasp` after the reach, `place`
    after the transfer); whether it succeeded. Reports it in ``info``: "skill" (name, ok,
    reason, steps) and, on a failure, "failure"."""
    skill = grasp if stage == "reach" else place
    result = skill(sim, layout, n_substeps)
    info["skill"] = {
        "name": skill.__name__,
        "ok": result.ok,
        "reason": result.reason,
        "steps": result.steps,
    }
    if not result.ok:
        info["failure"] = f"{skill.__name__} failed: {result.reason}"
    return result.ok
