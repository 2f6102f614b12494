"""The cell's MJCF model as plain Python: what `Simulation` reads from it or writes to it.

No MuJoCo here (`cfrs.envs.simulation` resolves these names to ids, loads the file and
writes the arrays into the model): where the model is, the bodies whose geoms form the
simulator's geom sets, the arm's home configuration, how deep a resting spool may sink before
a contact counts, and the obstacle bodies' poses and sizes for a layout (the unused ones
parked far away).
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from cfrs.envs.layout import MAX_OBSTACLES, CellSpec, Layout

#: Bodies of the UR5 links, base to flange.
ARM_BODIES: tuple[str, ...] = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
CLAW_BODIES: tuple[str, ...] = ("flange", "claw_finger_0", "claw_finger_1", "claw_finger_2")
#: Static bodies that count in distances, with the label reported for them.
ENV_BODIES: tuple[str, ...] = ("table", "platform", "beam", "humanoid")
MOUNT_BODIES: tuple[str, ...] = ("pedestal", "ur5_base")
#: Arm angles (rad) with the TCP at the nominal start A, (0.40, 0.20, 1.05), tool down
#: (``layout.TOOL_DOWN``), elbow up: the branch (shoulder +1, wrist -1, elbow +1) of
#: ``kinematics.ik_all``. The whole task is reachable on this branch without collision.
HOME_Q = np.array(
    [
        -2.924502339259538,
        -1.6938441777081863,
        1.7669382930152524,
        -1.643890442101963,
        -1.5707963267948966,
        -1.3537060124646416,
    ]
)
HOME_Q.setflags(write=False)
#: Depth (m) to which a carried spool may sink into the table or platform it rests on before
#: the contact counts as a collision (soft-contact resting depth is ~0.1 mm).
SPOOL_REST_TOLERANCE = 1e-3
#: Where unused obstacles wait: far from everything, above the floor, 0.5 m apart.
PARKED_OBSTACLES = np.array([10.0, 10.0, 1.0]) + np.arange(MAX_OBSTACLES)[:, None] * [0.5, 0.0, 0.0]


def model_path() -> resources.abc.Traversable:
    """Location of the cell's top-level MJCF file in the installed package."""
    return resources.files("cfrs.envs") / "assets" / "cell.xml"


def obstacle_mocap_poses(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Positions (MAX_OBSTACLES, 3) and MuJoCo quaternions (MAX_OBSTACLES, 4) of every
    obstacle body: the layout's boxes turned by their yaw, the unused ones parked."""
    n, obs = layout.n_obstacles, layout.obstacles
    pos = PARKED_OBSTACLES.copy()
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (MAX_OBSTACLES, 1))
    if n:
        pos[:n] = layout.obstacle_centers()
        quat[:n] = np.column_stack(
            [np.cos(obs[:, 2] / 2), np.zeros(n), np.zeros(n), np.sin(obs[:, 2] / 2)]
        )
    return pos, quat


def obstacle_half_extents(spec: CellSpec, sizes: np.ndarray) -> np.ndarray:
    """Half extents (MAX_OBSTACLES, 3) of the obstacle boxes: the layout's full ``sizes``
    for the first, the cell's paper box for the rest."""
    half = np.tile(0.5 * np.asarray(spec.obstacle_size, dtype=float), (MAX_OBSTACLES, 1))
    half[: len(sizes)] = 0.5 * np.asarray(sizes, dtype=float)
    return half
