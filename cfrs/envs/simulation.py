"""MuJoCo simulation of the textile work cell: the only module of cfrs that imports mujoco.

``Simulation`` owns one ``MjModel`` (``assets/cell.xml``, loaded from package data) and one
``MjData``. Every name is resolved to an id once, in the constructor. The task and the env
classes talk to the simulator only through this class. What it reads by name and the
plain arithmetic round it (body groups, `HOME_Q`, obstacle poses) are in `cfrs.envs.cell_model`;
the grasp test's geometry is `cfrs.envs.grasp`.

Geom sets (resolved once)
    ``arm``       the UR5 link geoms (shoulder_link ... wrist_3_link)
    ``claw``      the palm and the three fingers (bodies flange, claw_finger_*)
    ``spool``     the twelve wall boxes of the yarn spool
    ``obstacle``  one box per obstacle body; only the first ``layout.n_obstacles`` are active
    ``env``       floor, table, platform, beam and posts, humanoid (distances and contacts)
    ``mount``     pedestal and UR5 base housing (contacts only: the arm stands on them)

Distances and contacts (``min_distance``, ``collisions``)
    Exact distances (``mj_geomDistance``, branch and bound over NumPy lower bounds) and
    penetrating contacts of the arm, claw and carried spool; which pairs count, the bounds
    and the result types are in `cfrs.envs.proximity` (its docstring has the rules).

Stepping
    ``step`` sets the six position-servo targets (and the claw), runs ``n_substeps`` physics
    steps of 2 ms, then recomputes kinematics and contacts for the state it ends in, so every
    query after ``step`` describes the final state. MuJoCo's auto-reset is disabled in the
    MJCF: a diverged state is reported in ``StepInfo`` instead.

Rendering
    ``render_rgbd`` uses ``mujoco.Renderer`` (OpenGL; set ``MUJOCO_GL=egl`` before importing
    mujoco on a headless machine), created lazily so that a ``Simulation`` can be built in a
    forked worker before any GL context exists. ``raycast_depth`` gives the same depth
    without OpenGL, casting one ray per pixel with ``mj_multiRay``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from importlib import resources
from typing import NamedTuple

import mujoco
import numpy as np

from cfrs.envs import cell_model
from cfrs.envs.cameras import CAMERAS, Intrinsics, intrinsics, kinect_depth, pixel_rays
from cfrs.envs.cell_model import ARM_BODIES, HOME_Q, model_path  # re-exported
from cfrs.envs.grasp import CLAW_CLOSED, CLAW_OPEN, GraspResult, claws_in_core
from cfrs.envs.kinematics import JOINT_NAMES  # the arm's joints and their servos
from cfrs.envs.layout import CELL, MAX_OBSTACLES, CellSpec, Layout
from cfrs.envs.lighting import Lighting
from cfrs.envs.proximity import (
    CollisionReport,
    ContactRules,
    Proximity,
    bounding_box_half_sizes,
    nearest_pair,
    nothing_near,
    oriented_boxes,
    sphere_box_lower_bounds,
)

__all__ = [
    "ARM_BODIES",
    "CLAW_CLOSED",
    "CLAW_OPEN",
    "HOME_Q",
    "JOINT_NAMES",
    "CollisionReport",
    "GraspResult",
    "Proximity",
    "Simulation",
    "StepInfo",
    "model_path",
]

_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)


class StepInfo(NamedTuple):
    """What happened during ``Simulation.step``."""

    unstable: bool
    """The physics diverged (NaN/inf state or a MuJoCo bad-qacc/qpos/qvel warning)."""
    reason: str
    """Why it counts as unstable ('' when stable)."""


class _RgbdRenderer:
    """Offscreen OpenGL rendering of fixed cameras, colour and depth from one pass.

    `mujoco.Renderer` renders a second time for depth and always uses the model's full
    offscreen buffer; here each camera is drawn once into a buffer of the image's size and
    both buffers are read back (about 2x faster on software GL). Depth is linearised as
    `mujoco.Renderer` does (reverse-Z projection), in float64.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        self.model, self.width, self.height = model, width, height
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        saved = model.vis.global_.offwidth, model.vis.global_.offheight
        model.vis.global_.offwidth, model.vis.global_.offheight = width, height
        try:
            self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        finally:
            model.vis.global_.offwidth, model.vis.global_.offheight = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self.scene = mujoco.MjvScene(model, maxgeom=1000)
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            self.scene.flags[flag] = False
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.rect = mujoco.MjrRect(0, 0, width, height)
        extent = model.stat.extent
        far = np.float32(model.vis.map.zfar * extent)
        near = np.float32(model.vis.map.znear * extent)
        c = -(far + near) / (far - near)
        d = -(np.float32(2) * far * near) / (far - near)
        self._c, self._d = np.float32(-0.5) * c - np.float32(0.5), np.float32(-0.5) * d

    def render(self, data: mujoco.MjData, cameras) -> tuple[np.ndarray, np.ndarray]:
        n, h, w = len(cameras), self.height, self.width
        rgb = np.empty((n, h, w, 3), np.uint8)
        zbuf = np.empty((n, h, w), np.float32)
        self.gl.make_current()
        for k, cam in enumerate(cameras):
            self.camera.fixedcamid = cam
            mujoco.mjv_updateScene(
                self.model,
                data,
                self.option,
                None,
                self.camera,
                mujoco.mjtCatBit.mjCAT_ALL,
                self.scene,
            )
            mujoco.mjr_render(self.rect, self.scene, self.context)
            mujoco.mjr_readPixels(rgb[k], zbuf[k], self.rect, self.context)
        depth = (self._d / (zbuf.astype(np.float64) + self._c)).astype(np.float32)
        # OpenGL rows run bottom to top.
        return np.ascontiguousarray(rgb[:, ::-1]), np.ascontiguousarray(depth[:, ::-1])

    def close(self) -> None:
        self.context.free()
        self.gl.free()


class Simulation:
    """The work cell in MuJoCo: reset to a layout, step, query distances, contacts, grasp,
    render.

    Args:
        spec: cell dimensions (must be the ones the MJCF was built with; the default).
    """

    def __init__(self, spec: CellSpec = CELL) -> None:
        self.spec = spec
        self._after_step: list[Callable[[], None]] = []
        with resources.as_file(model_path()) as path:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._apply_spec()

        # ---- joints, actuators, sites -------------------------------------------------------
        jids = [m.joint(n).id for n in JOINT_NAMES]
        self.arm_qpos_adr = np.array([m.jnt_qposadr[j] for j in jids])
        self.arm_dof_adr = np.array([m.jnt_dofadr[j] for j in jids])
        self.arm_actuators = np.array([m.actuator(n).id for n in JOINT_NAMES])
        self.joint_low = m.jnt_range[jids, 0].copy()
        self.joint_high = m.jnt_range[jids, 1].copy()
        self.claw_actuator = np.array([m.actuator(f"claw_{i}").id for i in range(3)])
        self.claw_qpos_adr = np.array(
            [m.jnt_qposadr[m.joint(f"claw_finger_{k}").id] for k in range(3)]
        )
        self.tcp_site = m.site("tcp").id
        spool_joint = m.joint("spool_free").id
        self.spool_body = m.body("spool").id
        self.spool_qpos_adr = int(m.jnt_qposadr[spool_joint])
        self.spool_dof_adr = int(m.jnt_dofadr[spool_joint])
        self.flange_body = m.body("flange").id
        self.grasp_eq = m.equality("grasp").id
        self.obstacle_mocap = np.array(
            [m.body_mocapid[m.body(f"obstacle_{i}").id] for i in range(MAX_OBSTACLES)]
        )
        self.place_mocap = int(m.body_mocapid[m.body("place_target").id])
        self.camera_ids = tuple(m.camera(c.name).id for c in CAMERAS)
        self.camera_names = tuple(c.name for c in CAMERAS)
        self.nominal_camera_pos = m.cam_pos[list(self.camera_ids)].copy()
        self.nominal_camera_quat = m.cam_quat[list(self.camera_ids)].copy()
        """The cameras' poses as built (`set_camera_poses` moves them, this does not change)."""
        self.nominal_lighting = Lighting(
            m.light_diffuse.copy(),
            m.light_dir.copy(),
            m.vis.headlight.ambient.copy(),
            m.vis.headlight.diffuse.copy(),
        )
        """The lights as built (`set_lighting` changes them, this does not change)."""

        # ---- geom sets ----------------------------------------------------------------------
        def body_geoms(names: tuple[str, ...]) -> np.ndarray:
            ids = [m.body(n).id for n in names]
            return np.flatnonzero(np.isin(m.geom_bodyid, ids) & (m.geom_contype > 0))

        self.arm_geoms = body_geoms(ARM_BODIES)
        # The shoulder's only geom is a cylinder about the pan axis: its distance to anything
        # never changes, so it is left out of the distances (not of the contacts).
        self.distance_arm_geoms = body_geoms(ARM_BODIES[1:])
        self.claw_geoms = body_geoms(cell_model.CLAW_BODIES)
        self.spool_geoms = body_geoms(("spool",))
        # The contact hull and feet: what the carried spool brings into the distances.
        self.spool_hull_geoms = self.spool_geoms[m.geom_contype[self.spool_geoms] == 16]
        self.obstacle_geoms = np.array([m.geom(f"obstacle_{i}").id for i in range(MAX_OBSTACLES)])
        self.mount_geoms = body_geoms(cell_model.MOUNT_BODIES)
        self.floor_geom = m.geom("floor").id
        self.env_geoms = np.concatenate([[self.floor_geom], body_geoms(cell_model.ENV_BODIES)])
        labels = [m.body(int(b)).name for b in m.geom_bodyid]
        labels[self.floor_geom] = "floor"
        self._geom_label = tuple(labels)
        self._geom_names = tuple(m.geom(i).name for i in range(m.ngeom))

        # Contacts that count, with and without an attached spool.
        self._contacts = ContactRules(
            m.ngeom,
            np.concatenate([self.arm_geoms, self.claw_geoms]),
            self.claw_geoms,
            self.spool_geoms,
            body_geoms(("table", "platform")),
            cell_model.SPOOL_REST_TOLERANCE,
            self._geom_names,
        )

        # Distance pruning: robot side as bounding spheres, the other side as oriented boxes.
        self._robot_free = np.concatenate([self.distance_arm_geoms, self.claw_geoms])
        self._robot_attached = np.concatenate([self._robot_free, self.spool_hull_geoms])
        self._rbound_free = m.geom_rbound[self._robot_free].copy()
        self._rbound_attached = m.geom_rbound[self._robot_attached].copy()
        shapes = [mujoco.mjtGeom(t).name.removeprefix("mjGEOM_").lower() for t in m.geom_type]
        self._obb_half = bounding_box_half_sizes(shapes, m.geom_size, m.geom_rbound)
        self._fromto = np.zeros(6)

        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._scene_option = mujoco.MjvOption()
        self._ray_cache: dict[tuple[int, int, int], np.ndarray] = {}
        self._attached = False
        self._n_active = 0
        self._env_active = self.env_geoms
        self.reset_to_qpos0()

    # ---- state ------------------------------------------------------------------------------

    def reset_to_qpos0(self) -> None:
        """The model's reference state (arm at q = 0, no obstacles), mostly for tests."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.mocap_pos[self.obstacle_mocap] = cell_model.PARKED_OBSTACLES
        self._set_eq(False)
        mujoco.mj_forward(self.model, self.data)
        self._set_active(0)
        self._cache_obstacle_boxes()

    def _set_active(self, n: int) -> None:
        """Activate the first ``n`` obstacles (call after their poses are set and forwarded)."""
        self._n_active = n
        self._env_active = np.concatenate([self.env_geoms, self.obstacle_geoms[:n]])

    def _cache_obstacle_boxes(self) -> None:
        """World boxes of the active "other" geoms (static between resets), arranged for
        ``distance_lower_bounds``: one matrix product takes every robot point into every
        box frame."""
        m, d = self.model, self.data
        other = self._env_active
        R = d.geom_xmat[other].reshape(-1, 3, 3).copy()
        plane = m.geom_type[other] == mujoco.mjtGeom.mjGEOM_PLANE
        self._obb = oriented_boxes(R, d.geom_xpos[other], self._obb_half[other], plane)

    def _set_eq(self, active: bool) -> None:
        self.data.eq_active[self.grasp_eq] = active
        self._attached = active

    def reset(
        self,
        layout: Layout,
        q_arm: np.ndarray = HOME_Q,
        *,
        claw: float = CLAW_CLOSED,
        grasped: bool = False,
    ) -> None:
        """Put the spool, the obstacles and the placement marker where ``layout`` says, set
        the arm to ``q_arm`` at rest (servo targets = ``q_arm``), release any grasp, forward.

        ``grasped=True`` starts with the spool in the claw instead of on the table (for
        tasks that begin after the grasp): the spool centre at the TCP, its axis along the
        tool axis, welded."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        s = layout.spec
        n = layout.n_obstacles
        if n > MAX_OBSTACLES:
            raise ValueError(f"layout has {n} obstacles, the model has {MAX_OBSTACLES}")
        q_arm = np.asarray(q_arm, dtype=float)
        d.qpos[self.arm_qpos_adr] = q_arm
        d.ctrl[self.arm_actuators] = q_arm
        d.qpos[self.claw_qpos_adr] = claw
        d.ctrl[self.claw_actuator] = claw
        d.qpos[self.spool_qpos_adr : self.spool_qpos_adr + 7] = [*layout.spool_center, 1, 0, 0, 0]
        self._put_obstacles(layout)
        d.mocap_pos[self.place_mocap] = [*layout.place_xy, s.platform_z + 0.0005]
        self._set_eq(False)
        mujoco.mj_forward(m, d)
        self._set_active(n)
        self._cache_obstacle_boxes()
        if grasped:
            tcp, R = self.tcp_pose()
            self.set_spool_pose(tcp, R @ np.diag([1.0, -1.0, -1.0]))
            result = self.attach_spool()
            if not result.ok:
                raise RuntimeError(f"could not attach the spool at reset: {result.reason}")

    def place_obstacles(self, layout: Layout) -> None:
        """Put the obstacles where ``layout`` says (sizes, poses, the distance pruning) and
        forward, leaving the arm, the claw and the spool as they are: the same state in
        another clutter. Placing the first layout back restores the simulation to the bit."""
        if layout.n_obstacles > MAX_OBSTACLES:
            raise ValueError(
                f"layout has {layout.n_obstacles} obstacles, the model has {MAX_OBSTACLES}"
            )
        self._put_obstacles(layout)
        mujoco.mj_forward(self.model, self.data)
        self._set_active(layout.n_obstacles)
        self._cache_obstacle_boxes()

    def _put_obstacles(self, layout: Layout) -> None:
        """The obstacles' sizes and mocap poses of ``layout`` (forward after)."""
        self._size_obstacles(layout.obstacle_sizes)
        pos, quat = cell_model.obstacle_mocap_poses(layout)
        self.data.mocap_pos[self.obstacle_mocap] = pos
        self.data.mocap_quat[self.obstacle_mocap] = quat

    def _size_obstacles(self, sizes: np.ndarray) -> None:
        """Give the first obstacle geoms the layout's full extents (the rest the paper's box),
        in MuJoCo (`_resize_boxes`) and in the bounding boxes of the distance pruning."""
        half = cell_model.obstacle_half_extents(self.spec, sizes)
        self._resize_boxes(self.obstacle_geoms, half)
        self._obb_half[self.obstacle_geoms] = half

    def _resize_boxes(self, geoms: np.ndarray, half: np.ndarray) -> None:
        """Give box geoms new half extents, with every bound MuJoCo derives from the size:
        the bounding sphere and box, and the box in the body's bounding-volume hierarchy.
        The collision phase prunes by the last, and a stale one (the MJCF's size) silently
        drops the contacts of the part that grew (a carried spool sank 3 cm into a resized
        post with no contact)."""
        m = self.model
        half = np.broadcast_to(np.asarray(half, dtype=float), (len(geoms), 3))
        m.geom_size[geoms] = half
        m.geom_rbound[geoms] = np.linalg.norm(half, axis=1)
        m.geom_aabb[geoms, 3:] = half
        for g in geoms:
            body = m.geom_bodyid[g]
            if m.body_bvhnum[body] != 1:
                raise RuntimeError(
                    f"geom {m.geom(g).name}: resizable geoms need a body of their own"
                )
            m.bvh_aabb[m.body_bvhadr[body]] = m.geom_aabb[g]

    def _apply_spec(self) -> None:
        """Build the spec's platform (the MJCF has the paper cell's): the cluttered cell's
        is larger (`layout.CLUTTERED`)."""
        m, box = self.model, self.spec.platform
        g = m.geom("platform").id
        m.geom_pos[g] = 0.5 * (np.asarray(box.hi) + np.asarray(box.lo))
        self._resize_boxes(np.array([g]), 0.5 * (np.asarray(box.hi) - np.asarray(box.lo)))

    def set_spool_pose(self, pos: np.ndarray, rot: np.ndarray | None = None) -> None:
        """Teleport the (free) spool: centre ``pos``, rotation ``rot`` (default upright), at
        rest; update kinematics and contacts."""
        quat = np.array([1.0, 0.0, 0.0, 0.0])
        if rot is not None:
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=float).ravel())
        a = self.spool_qpos_adr
        self.data.qpos[a : a + 3] = pos
        self.data.qpos[a + 3 : a + 7] = quat
        self.data.qvel[self.spool_dof_adr : self.spool_dof_adr + 6] = 0.0
        self._update_position()

    def set_arm(self, q_arm: np.ndarray) -> None:
        """Teleport the arm to ``q_arm`` at rest (targets = ``q_arm``) and update kinematics
        and contacts; the rest of the state is kept. A carried spool follows only after the
        next ``step`` (the weld pulls it)."""
        self.data.qpos[self.arm_qpos_adr] = q_arm
        self.data.qvel[self.arm_dof_adr] = 0.0
        self.data.ctrl[self.arm_actuators] = q_arm
        self._update_position()

    def _update_position(self) -> None:
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)

    def step(
        self, ctrl_targets: np.ndarray, n_substeps: int = 20, claw: float | None = None
    ) -> StepInfo:
        """Set the arm's servo targets (rad, clipped to the joint limits) and, if given, the
        claw target, then advance ``n_substeps`` physics steps."""
        status = self._advance(ctrl_targets, n_substeps, claw)
        for callback in self._after_step:
            callback()
        return status

    @contextlib.contextmanager
    def after_each_step(self, callback: Callable[[], None]) -> Iterator[None]:
        """Call `callback` after every `step` while the block runs, the scripted skills' steps
        and unstable ones included: how the video and trajectory recorders sample."""
        self._after_step.append(callback)
        try:
            yield
        finally:
            self._after_step.remove(callback)

    def _advance(self, ctrl_targets: np.ndarray, n_substeps: int, claw: float | None) -> StepInfo:
        m, d = self.model, self.data
        d.ctrl[self.arm_actuators] = np.clip(ctrl_targets, self.joint_low, self.joint_high)
        if claw is not None:
            d.ctrl[self.claw_actuator] = claw
        before = [d.warning[w].number for w in _WARNINGS]
        mujoco.mj_step(m, d, nstep=n_substeps)
        self._update_position()
        for w, b in zip(_WARNINGS, before, strict=True):
            if d.warning[w].number > b:
                return StepInfo(True, f"MuJoCo warning {mujoco.mjtWarning(w).name}")
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return StepInfo(True, "non-finite state")
        return StepInfo(False, "")

    @property
    def time(self) -> float:
        return float(self.data.time)

    def qpos_arm(self) -> np.ndarray:
        return self.data.qpos[self.arm_qpos_adr].copy()

    def qvel_arm(self) -> np.ndarray:
        return self.data.qvel[self.arm_dof_adr].copy()

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation matrix (3, 3) (columns: tool axes) in the world."""
        return (
            self.data.site_xpos[self.tcp_site].copy(),
            self.data.site_xmat[self.tcp_site].reshape(3, 3).copy(),
        )

    def spool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Spool centre (3,) and rotation matrix (3, 3)."""
        b = self.spool_body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    @property
    def n_obstacles(self) -> int:
        return self._n_active

    @property
    def spool_attached(self) -> bool:
        return self._attached

    # ---- grasp ------------------------------------------------------------------------------

    def grasp_check(self, max_tilt_deg: float = 10.0) -> GraspResult:
        """Whether the claws are inside the spool's core (`grasp.claws_in_core`: within the
        core radius of the spool axis, between its bottom and top, the tool axis within
        ``max_tilt_deg`` of the spool axis)."""
        return claws_in_core(self.spec, *self.tcp_pose(), *self.spool_pose(), max_tilt_deg)

    def attach_spool(self) -> GraspResult:
        """Weld the spool to the claw in its current relative pose, if the claws are in the
        core (``grasp_check``)."""
        if self._attached:
            return GraspResult(False, "spool already attached")
        check = self.grasp_check()
        if not check.ok:
            return check
        m, d = self.model, self.data
        # Weld data: anchor (3), relative pose of body2 in body1 (pos 3, quat 4), torquescale.
        f, sp = self.flange_body, self.spool_body
        Rf = d.xmat[f].reshape(3, 3)
        relpos = Rf.T @ (d.xpos[sp] - d.xpos[f])
        qf_inv = np.empty(4)
        mujoco.mju_negQuat(qf_inv, d.xquat[f])
        relquat = np.empty(4)
        mujoco.mju_mulQuat(relquat, qf_inv, d.xquat[sp])
        m.eq_data[self.grasp_eq, 0:3] = 0.0
        m.eq_data[self.grasp_eq, 3:6] = relpos
        m.eq_data[self.grasp_eq, 6:10] = relquat
        m.eq_data[self.grasp_eq, 10] = 1.0
        self._set_eq(True)
        return GraspResult(True, "")

    def release_spool(self) -> GraspResult:
        """Deactivate the grasp weld."""
        if not self._attached:
            return GraspResult(False, "no spool attached")
        self._set_eq(False)
        return GraspResult(True, "")

    # ---- distances and contacts -------------------------------------------------------------

    def _robot_side(self, carried: bool = True) -> tuple[np.ndarray, np.ndarray]:
        if self._attached and carried:
            return self._robot_attached, self._rbound_attached
        return self._robot_free, self._rbound_free

    def distance_lower_bounds(self, carried: bool = True) -> np.ndarray:
        """Lower bounds (n_robot, n_other) of the distance of every pair that
        ``min_distance`` considers: the robot geom's bounding sphere against the other
        geom's bounding box (exact for boxes, conservative otherwise)."""
        robot, r = self._robot_side(carried)
        return sphere_box_lower_bounds(self.data.geom_xpos[robot], r, self._obb)

    def static_labels(self) -> tuple[str, ...]:
        """The labels `min_distance` reports and can ``ignore`` ("beam", "obstacle_0", ...)."""
        return tuple(dict.fromkeys(self._geom_label[int(g)] for g in self._env_active))

    def min_distance(
        self, cutoff: float = 0.5, ignore: tuple[str, ...] = (), carried: bool = True
    ) -> Proximity:
        """Exact minimum distance from the arm, claw and carried spool to the obstacles and
        the static cell (see the module docstring), capped at ``cutoff`` (m). ``ignore``
        leaves out the parts with those labels (e.g. "platform" while a spool is set on it);
        ``carried=False`` leaves out a carried spool."""
        m, d = self.model, self.data
        robot, _ = self._robot_side(carried)
        other = self._env_active
        lb = self.distance_lower_bounds(carried)
        if ignore:
            skip = np.array([self._geom_label[int(g)] in ignore for g in other])
            lb[:, skip] = np.inf
        lb = lb.ravel()
        fromto = self._fromto
        best, pair, best_ft = cutoff, None, None
        n_other = self._obb.n
        cand = np.flatnonzero(lb < cutoff)
        for k in cand[np.argsort(lb[cand])].tolist():
            if lb[k] >= best:
                break
            g1, g2 = int(robot[k // n_other]), int(other[k % n_other])
            dist = mujoco.mj_geomDistance(m, d, g1, g2, best, fromto)
            if dist < best:
                best, pair, best_ft = dist, (g1, g2), fromto.copy()
        if pair is None:
            return nothing_near(cutoff)
        names = self._geom_names
        return nearest_pair(
            best, best_ft, self._geom_label[pair[1]], names[pair[0]], names[pair[1]]
        )

    def brute_force_min_distance(self, cutoff: float = 0.5) -> tuple[float, str, str]:
        """``min_distance`` without pruning (every pair through ``mj_geomDistance``); for
        tests and benchmarks."""
        best, names = cutoff, ("", "")
        for g1 in self._robot_side()[0]:
            for g2 in self._env_active:
                dist = mujoco.mj_geomDistance(self.model, self.data, int(g1), int(g2), cutoff, None)
                if dist < best:
                    best, names = dist, (self._geom_names[g1], self._geom_names[g2])
        return float(best), *names

    def collisions(self) -> CollisionReport:
        """Penetrating contacts of the arm, claw or carried spool (see module docstring)."""
        d = self.data
        n = d.ncon
        return self._contacts.report(d.contact.geom[:n], d.contact.dist[:n], self._attached)

    # ---- cameras ----------------------------------------------------------------------------

    def _renderer(self, width: int, height: int) -> _RgbdRenderer:
        r = self._renderers.get((width, height))
        if r is None:
            r = _RgbdRenderer(self.model, width, height)
            self._renderers[(width, height)] = r
        return r

    def render_rgbd(
        self,
        width: int = 640,
        height: int = 480,
        rng: np.random.Generator | None = None,
        *,
        kinect: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """RGB (3, H, W, 3) uint8 and metric z-depth (3, H, W) float32 of the three cameras,
        with OpenGL: one render per camera, colour and depth read from the same frame.
        ``kinect=True`` applies the Kinect depth model (range clipping to 0.5-4.5 m, and noise
        and missing pixels when ``rng`` is given, ``cameras.kinect_depth``); ``kinect=False``
        returns the renderer's true depth."""
        rgb, depth = self._renderer(width, height).render(self.data, self.camera_ids)
        if kinect:
            depth = kinect_depth(depth, rng)
        return rgb, depth

    def raycast_depth(
        self,
        width: int,
        height: int,
        rng: np.random.Generator | None = None,
        *,
        geomgroup: str = "visual",
        kinect: bool = True,
        max_range: float = 10.0,
    ) -> np.ndarray:
        """Metric z-depth (3, H, W) float32 of the three cameras without OpenGL: one
        ``mj_multiRay`` per camera through the pixel centres of its pinhole model.
        ``geomgroup='visual'`` sees what the renderer draws (groups 0-2), ``'collision'``
        group 0 only (without visual-only geoms such as the placement marker). Misses read 0
        (``kinect=True``) or ``max_range``."""
        m, d = self.model, self.data
        groups = {"visual": [1, 1, 1, 0, 0, 0], "collision": [1, 0, 0, 0, 0, 0]}[geomgroup]
        group = np.array(groups, np.uint8)
        out = np.empty((len(self.camera_ids), height, width), np.float32)
        n = width * height
        geomid = np.empty(n, np.int32)
        dist = np.empty(n, np.float64)
        for k, (cam, spec) in enumerate(zip(self.camera_ids, CAMERAS, strict=True)):
            key = (width, height, k)
            local = self._ray_cache.get(key)
            if local is None:
                if abs(spec.fovy - m.cam_fovy[cam]) > 1e-9:
                    raise ValueError(f"{spec.name}: fovy differs between MJCF and cameras.py")
                local = pixel_rays(width, height, spec.fovy).reshape(-1, 3)
                self._ray_cache[key] = local
            R = d.cam_xmat[cam].reshape(3, 3)
            vec = np.ascontiguousarray(local @ R.T).ravel()
            mujoco.mj_multiRay(
                m, d, d.cam_xpos[cam], vec, group, 1, -1, geomid, dist, None, n, max_range
            )
            # Rays have unit forward component, so the ray parameter is the z-depth.
            dist[geomid < 0] = max_range
            out[k] = dist.reshape(height, width)
        if kinect:
            out = kinect_depth(np.where(out >= max_range, 0.0, out), rng)
        return out

    def set_camera_poses(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """Mount the three cameras at ``pos`` (3, 3) and MuJoCo ``quat`` (3, 4) in the world.
        Both renderers see the change from the next ``mj_forward`` or step, which recomputes
        the cameras' world frames."""
        ids = list(self.camera_ids)
        self.model.cam_pos[ids] = pos
        self.model.cam_quat[ids] = quat

    def set_lighting(self, lighting: Lighting) -> None:
        """Light the cell with ``lighting`` (`cfrs.envs.lighting`): the next RGB render sees
        it (the directions from the next ``mj_forward`` or step). Depth does not change."""
        m = self.model
        m.light_diffuse[:] = lighting.diffuse
        m.light_dir[:] = lighting.direction
        m.vis.headlight.ambient[:] = lighting.headlight_ambient
        m.vis.headlight.diffuse[:] = lighting.headlight_diffuse

    def camera_intrinsics(self, width: int, height: int) -> tuple[Intrinsics, ...]:
        """Kinect intrinsics (fx, fy, cx, cy) of every camera at this resolution."""
        return tuple(
            intrinsics(width, height, float(self.model.cam_fovy[c])) for c in self.camera_ids
        )

    def close(self) -> None:
        """Free the GL contexts (the simulation itself stays usable)."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
