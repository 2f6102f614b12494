"""Camera-pose perturbation (`camera_jitter`): the robustness test of the RGB-D policies."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs.envs.cameras import jittered_poses

JITTER = (0.02, 2.0)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def test_jittered_poses_agree_with_scipy_intrinsic_euler_angles():
    """Each camera turns by three angles about its own x, y, z axes (intrinsic XYZ in
    SciPy's terms) and moves by a world offset, drawn in that order from the generator."""
    pos = np.array([[1.0, 2.0, 3.0], [0.0, -1.0, 2.0]])
    quat = Rotation.random(2, random_state=4).as_quat(scalar_first=True)
    new_pos, new_quat = jittered_poses(np.random.default_rng(7), pos, quat, *JITTER)
    rng = np.random.default_rng(7)
    offsets = rng.uniform(-JITTER[0], JITTER[0], (2, 3))
    angles = rng.uniform(-JITTER[1], JITTER[1], (2, 3))
    np.testing.assert_allclose(new_pos, pos + offsets)
    for k in range(2):
        expected = quat_matrix(quat[k]) @ Rotation.from_euler("XYZ", angles[k], True).as_matrix()
        np.testing.assert_allclose(quat_matrix(new_quat[k]), expected, atol=1e-12)
        assert np.linalg.norm(new_quat[k]) == pytest.approx(1.0)
    # No jitter: the poses come back unchanged.
    same_pos, same_quat = jittered_poses(np.random.default_rng(7), pos, quat, 0.0, 0.0)
    np.testing.assert_array_equal(same_pos, pos)
    np.testing.assert_allclose(same_quat, quat, atol=1e-15)


def camera_frames(env) -> tuple[np.ndarray, np.ndarray]:
    sim = env.unwrapped.sim
    ids = list(sim.camera_ids)
    return sim.data.cam_xpos[ids].copy(), sim.data.cam_xmat[ids].reshape(-1, 3, 3).copy()


def make(jitter=(0.0, 0.0), **kwargs):
    return gym.make(
        "cfrs/TextileReach-v0",
        obs_mode="rgbd",
        renderer="raycast",
        camera_width=16,
        camera_height=12,
        camera_jitter=jitter,
        **kwargs,
    )


def test_each_reset_moves_the_cameras_within_the_bounds_and_keeps_the_layout():
    still, moved = make(), make(JITTER)
    nominal_pos, nominal_mat = None, None
    poses = []
    for seed in (0, 1, 0):
        obs0, _ = still.reset(seed=seed)
        obs1, _ = moved.reset(seed=seed)
        # The jitter is drawn after the layout: the same seed gives the same scene.
        for field in ("spool_xy", "place_xy", "start_tcp", "obstacles"):
            np.testing.assert_array_equal(
                getattr(moved.unwrapped.layout, field), getattr(still.unwrapped.layout, field)
            )
        nominal_pos, nominal_mat = camera_frames(still)
        pos, mat = camera_frames(moved)
        shift = pos - nominal_pos
        assert np.all(np.abs(shift) <= JITTER[0] + 1e-12) and np.abs(shift).max() > 1e-3
        for r0, r1 in zip(nominal_mat, mat, strict=True):
            turn = Rotation.from_matrix(r0.T @ r1).as_euler("XYZ", degrees=True)
            assert np.all(np.abs(turn) <= JITTER[1] + 1e-9)
        assert not np.array_equal(obs0["depth"], obs1["depth"])
        poses.append((pos, obs1["depth"]))
    # Seeded: the same seed moves them the same way; another seed another way.
    np.testing.assert_array_equal(poses[0][0], poses[2][0])
    np.testing.assert_array_equal(poses[0][1], poses[2][1])
    assert not np.allclose(poses[0][0], poses[1][0])
    # The unperturbed env's cameras stay at the poses of the MJCF.
    sim = still.unwrapped.sim
    np.testing.assert_array_equal(sim.model.cam_pos[list(sim.camera_ids)], sim.nominal_camera_pos)


def test_no_jitter_leaves_every_image_unchanged():
    a = gym.make(
        "cfrs/TextileReach-v0",
        obs_mode="rgbd",
        renderer="raycast",
        camera_width=16,
        camera_height=12,
    )
    b = make((0.0, 0.0))
    for env in (a, b):
        env.reset(seed=3)
    action = np.full(6, 0.3, np.float32)
    for _ in range(3):
        oa, *_ = a.step(action)
        ob, *_ = b.step(action)
        np.testing.assert_array_equal(oa["depth"], ob["depth"])


@pytest.mark.render
def test_both_renderers_see_the_moved_cameras():
    """OpenGL reads the cameras' frames from the model, the ray caster from the data: after
    the jitter their depths still agree pixel by pixel."""
    env = gym.make(
        "cfrs/TextileReach-v0",
        obs_mode="rgbd",
        camera_width=32,
        camera_height=24,
        camera_jitter=(0.05, 5.0),
    )
    env.reset(seed=5)
    sim = env.unwrapped.sim
    _, gl = sim.render_rgbd(32, 24, kinect=False)
    ray = sim.raycast_depth(32, 24, kinect=False)
    far = 0.99 * sim.model.vis.map.zfar * sim.model.stat.extent
    both = (gl < far) & (ray < 10.0)
    assert both.mean() > 0.5
    assert np.mean(np.abs(gl - ray)[both] < 0.01) > 0.95


@pytest.mark.parametrize(
    ("jitter", "obs_mode", "message"),
    [
        ((0.2, 1.0), "rgbd", "shift must be in"),
        ((0.01, 30.0), "rgbd", "angle must be in"),
        ((float("nan"), 1.0), "rgbd", "shift must be in"),
        ((0.01, -1.0), "rgbd", "angle must be in"),
        ((0.01,), "rgbd", "two numbers"),
        ("x", "rgbd", "two numbers"),
        ((0.02, 2.0), "state", "obs_mode 'state' does not read"),
    ],
)
def test_bad_camera_jitter_is_refused_by_name(jitter, obs_mode, message):
    with pytest.raises(ValueError, match="camera_jitter") as err:
        gym.make("cfrs/TextileReach-v0", obs_mode=obs_mode, camera_jitter=jitter)
    assert message in str(err.value)
