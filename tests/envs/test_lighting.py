"""Lighting changes (`lighting`): the robustness test of policies on RGB images."""

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs.envs.lighting import TINT, TURN_DEG, Lighting, varied_lighting

NOMINAL = Lighting(
    np.array([[0.55, 0.55, 0.55], [0.25, 0.25, 0.25]]),
    np.array([[-0.3, 0.4, -1.0], [0.4, -0.3, -1.0]]) / np.sqrt(1.25),
    np.array([0.35, 0.35, 0.35]),
    np.array([0.45, 0.45, 0.45]),
)


def test_varied_lighting_draws_brightness_tint_and_turn_in_that_order():
    """Recomputed from the same draws with SciPy's rotations: each colour scaled and tinted
    within its bounds, each direction turned about the vertical with its elevation kept."""
    strength = 0.5
    got = varied_lighting(np.random.default_rng(11), NOMINAL, strength)
    rng = np.random.default_rng(11)
    brightness = rng.uniform(1 - strength, 1 + strength, 4)
    tint = rng.uniform(-TINT * strength, TINT * strength, 4)
    turns = rng.uniform(-TURN_DEG * strength, TURN_DEG * strength, 2)
    colours = [*NOMINAL.diffuse, NOMINAL.headlight_ambient, NOMINAL.headlight_diffuse]
    expected = [
        np.clip(c * b * np.array([1 + t, 1, 1 - t]), 0, 1)
        for c, b, t in zip(colours, brightness, tint, strict=True)
    ]
    np.testing.assert_allclose(got.diffuse, expected[:2])
    np.testing.assert_allclose(got.headlight_ambient, expected[2])
    np.testing.assert_allclose(got.headlight_diffuse, expected[3])
    turned = Rotation.from_euler("z", turns[:, None], degrees=True).apply(NOMINAL.direction)
    np.testing.assert_allclose(got.direction, turned, atol=1e-12)
    np.testing.assert_allclose(got.direction[:, 2], NOMINAL.direction[:, 2], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(got.direction, axis=1), 1.0)
    # Brightness within [1 - s, 1 + s] of the nominal, before the tint.
    green = got.diffuse[:, 1] / NOMINAL.diffuse[:, 1]
    assert np.all((green >= 1 - strength) & (green <= 1 + strength))
    assert not np.allclose(got.diffuse, NOMINAL.diffuse)


def test_strength_zero_draws_nothing_and_returns_the_nominal():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    same = varied_lighting(rng, NOMINAL, 0.0)
    assert rng.bit_generator.state == state
    for a, b in zip(same, NOMINAL, strict=True):
        np.testing.assert_array_equal(a, b)
    # A copy: changing it does not change the nominal.
    same.diffuse[0, 0] = 0.0
    assert NOMINAL.diffuse[0, 0] == 0.55


def make(lighting=None):
    extra = {} if lighting is None else {"lighting": lighting}
    return gym.make(
        "cfrs/ClutteredReach-v0", obs_mode="rgbd", camera_width=32, camera_height=24, **extra
    )


@pytest.mark.render
def test_each_reset_relights_the_rgb_and_keeps_depth_layout_and_seeding():
    plain, zero, lit = make(), make(0.0), make(0.6)
    images = []
    for seed in (4, 5, 4):
        p, _ = plain.reset(seed=seed)
        z, _ = zero.reset(seed=seed)
        q, _ = lit.reset(seed=seed)
        # Strength 0 is no change at all; the lighting is drawn after the layout.
        np.testing.assert_array_equal(p["rgb"], z["rgb"])
        np.testing.assert_array_equal(
            lit.unwrapped.layout.obstacles, plain.unwrapped.layout.obstacles
        )
        np.testing.assert_array_equal(q["depth"], p["depth"])  # a Kinect's depth sees no lamp
        for key in ("joints", "stage", "route"):
            np.testing.assert_array_equal(q[key], p[key])
        assert np.abs(q["rgb"].astype(int) - p["rgb"].astype(int)).mean() > 1.0
        images.append(q["rgb"])
    np.testing.assert_array_equal(images[0], images[2])  # the same seed, the same light
    assert not np.array_equal(images[0], images[1])
    sim = plain.unwrapped.sim
    np.testing.assert_array_equal(sim.model.light_diffuse, sim.nominal_lighting.diffuse)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"lighting": 0.95}, r"lighting must be in \[0, 0.9\], got 0.95"),
        ({"lighting": -0.1}, r"lighting must be in \[0, 0.9\]"),
        ({"lighting": float("nan")}, r"lighting must be in \[0, 0.9\]"),
        ({"lighting": "bright"}, "lighting must be a number"),
        ({"lighting": True}, "lighting must be a number"),
        ({"lighting": 0.3, "obs_mode": "state"}, "obs_mode 'state' does not read"),
        ({"lighting": 0.3, "renderer": "raycast"}, "renderer 'raycast' does not make"),
    ],
)
def test_bad_lighting_is_refused_by_name(kwargs, message):
    kwargs = {"obs_mode": "rgbd", **kwargs}
    with pytest.raises(ValueError, match=message):
        gym.make("cfrs/ClutteredReach-v0", **kwargs)
