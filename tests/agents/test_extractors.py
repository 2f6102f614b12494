import numpy as np
import pytest
import torch as th

from cfrs.agents import AgentConfig, RGBDExtractor, make_agent
from cfrs.agents.extractors import camera_images, normalise_depth
from tests.agents.fakes import FakeEnv, rgbd_space


def _batch(space, b, rng):
    out = {}
    for key, sub in space.spaces.items():
        if key == "depth":
            out[key] = rng.integers(0, 6000, (b, *sub.shape)).astype(np.uint16)
        elif key == "rgb":
            out[key] = rng.integers(0, 256, (b, *sub.shape)).astype(np.uint8)
        else:
            out[key] = rng.uniform(-1, 1, (b, *sub.shape)).astype(np.float32)
    return out


@pytest.mark.parametrize(("h", "w"), [(24, 32), (64, 64)])
def test_output_shape_and_dtype(h, w):
    space = rgbd_space(h, w)
    extractor = RGBDExtractor(space, features_dim=96)
    obs = _batch(space, 5, np.random.default_rng(0))
    features = extractor({k: th.as_tensor(v).float() for k, v in obs.items()})
    assert features.shape == (5, 96)
    assert features.dtype == th.float32
    assert extractor.in_channels == 4


def test_depth_is_its_own_normalised_channel():
    space = rgbd_space(4, 5)
    rng = np.random.default_rng(1)
    obs = _batch(space, 2, rng)
    obs["depth"][0, 1, 2, 3] = 0  # invalid reading
    obs["depth"][0, 1, 2, 4] = 9000  # beyond the 4.5 m range
    obs["depth"][1, 2, 0, 0] = 2250  # 2.25 m -> 0.5
    images = camera_images({k: th.as_tensor(v) for k, v in obs.items()})
    assert images.shape == (2, 3, 4, 4, 5)  # (B, cams, RGB + depth, H, W)
    # RGB channels: rgb[b, cam, y, x, c] / 255 -> images[b, cam, c, y, x]
    np.testing.assert_allclose(
        images[:, :, :3].numpy(), obs["rgb"].transpose(0, 1, 4, 2, 3) / 255.0, rtol=1e-6
    )
    depth = images[:, :, 3].numpy()
    np.testing.assert_allclose(
        depth, np.clip(obs["depth"] / 4500.0, 0, 1), rtol=1e-6
    )  # not squeezed into uint8
    assert depth[0, 1, 2, 3] == 0.0
    assert depth[0, 1, 2, 4] == 1.0
    assert depth[1, 2, 0, 0] == pytest.approx(0.5)
    assert normalise_depth(th.tensor([0.0, 450.0, 4500.0])).tolist() == pytest.approx(
        [0.0, 0.1, 1.0]
    )


def test_depth_only_space_of_the_raycast_renderer():
    space = rgbd_space(24, 32, rgb=False)
    extractor = RGBDExtractor(space, features_dim=32)
    assert extractor.in_channels == 1
    obs = _batch(space, 3, np.random.default_rng(2))
    assert extractor({k: th.as_tensor(v).float() for k, v in obs.items()}).shape == (3, 32)


def test_sb3_hands_the_extractor_raw_values():
    """SB3 must not divide the uint16 depth (or the rgb) by 255 before the extractor."""
    env = FakeEnv("rgbd", height=24, width=32)
    config = AgentConfig(buffer_size=50, features_dim=32, net_arch=(32,))
    model = make_agent(config, env)
    assert model.policy.normalize_images is False
    assert isinstance(model.actor.features_extractor, RGBDExtractor)
    assert model.replay_buffer.observations["depth"].dtype == np.uint16

    seen = {}

    def grab(module, args):
        seen.update({k: v.detach().clone() for k, v in args[0].items()})

    model.actor.features_extractor.register_forward_pre_hook(grab)
    obs, _ = env.reset(seed=0)
    model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(seen["depth"][0].numpy(), obs["depth"].astype(np.float32))
    np.testing.assert_array_equal(seen["rgb"][0].numpy(), obs["rgb"].astype(np.float32))
    assert seen["depth"].max() > 255  # raw millimetres reach the extractor

    # and through the replay buffer (the training path)
    model.learn(40)  # learning_starts default 1000 > 40: fills the buffer only
    sample = model.replay_buffer.sample(8)
    seen.clear()
    model.actor(sample.observations)
    assert seen["depth"].dtype == th.float32
    assert seen["depth"].max() > 255
