import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3

from cfrs.agents.set_encoder import (
    SET_KINDS,
    ObstacleSetEncoder,
    StateWithObstacleSetExtractor,
    set_encoder_policy_kwargs,
)

N_ITEMS, ITEM_DIM = 10, 9
SET_START = 20
OBS_DIM = 63 + N_ITEMS * ITEM_DIM
INVARIANT = ("deepsets", "attention")


def random_items(batch: int, counts: list[int], seed: int = 0) -> th.Tensor:
    """Obstacle blocks laid out as the env writes them: real rows first, zero padding after."""
    g = th.Generator().manual_seed(seed)
    items = th.zeros(batch, N_ITEMS, ITEM_DIM)
    for b, count in enumerate(counts):
        items[b, :count, 0] = 1.0
        items[b, :count, 1:4] = th.rand(count, 3, generator=g) * 2 - 1
        items[b, :count, 4:7] = th.rand(count, 3, generator=g) * 0.2 + 0.05
        yaw = th.rand(count, generator=g) * np.pi
        items[b, :count, 7], items[b, :count, 8] = th.cos(2 * yaw), th.sin(2 * yaw)
    return items


def permute_real_rows(items: th.Tensor, counts: list[int], seed: int) -> th.Tensor:
    g = th.Generator().manual_seed(seed)
    out = items.clone()
    for b, count in enumerate(counts):
        out[b, :count] = items[b, th.randperm(count, generator=g)]
    return out


def encoder(kind: str) -> ObstacleSetEncoder:
    th.manual_seed(0)
    return ObstacleSetEncoder(N_ITEMS, ITEM_DIM, kind, out_dim=32)


COUNTS = [10, 7, 3, 1, 0]


@pytest.mark.parametrize("kind", INVARIANT)
def test_invariant_kinds_ignore_row_order(kind):
    net = encoder(kind)
    items = random_items(len(COUNTS), COUNTS)
    out = net(items)
    for seed in range(5):
        th.testing.assert_close(net(permute_real_rows(items, COUNTS, seed)), out, atol=1e-5, rtol=0)
    # Real rows may also sit anywhere among the padding rows.
    scattered = items.flip(1)
    th.testing.assert_close(net(scattered), out, atol=1e-5, rtol=0)


@pytest.mark.parametrize("kind", SET_KINDS)
def test_padding_row_contents_do_not_matter(kind):
    net = encoder(kind)
    items = random_items(len(COUNTS), COUNTS)
    garbage = items.clone()
    for b, count in enumerate(COUNTS):
        garbage[b, count:, 1:] = th.randn(N_ITEMS - count, ITEM_DIM - 1) * 1e3
        garbage[b, count:, 0] = 0.0
    garbage[1, -1, 3] = float("nan")
    garbage[-1, 0, 5] = float("inf")
    assert th.equal(net(garbage), net(items))


def test_flat_kind_depends_on_row_order():
    net = encoder("flat")
    counts = [10, 7, 3]
    items = random_items(len(counts), counts)
    permuted = permute_real_rows(items, counts, seed=1)
    assert not th.allclose(net(permuted), net(items), atol=1e-3)


@pytest.mark.parametrize("kind", SET_KINDS)
def test_no_obstacles_gives_finite_features(kind):
    net = encoder(kind)
    out = net(th.zeros(3, N_ITEMS, ITEM_DIM))
    assert out.shape == (3, 32)
    assert th.isfinite(out).all()
    out.sum().backward()
    assert all(th.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)


def test_attention_reads_the_learned_empty_embedding_for_no_obstacles():
    net = encoder("attention")
    with th.no_grad():
        net.empty.fill_(0.5)
    expected = net.head(th.cat([net.empty, th.zeros(1)]).unsqueeze(0))
    th.testing.assert_close(net(th.zeros(1, N_ITEMS, ITEM_DIM)), expected)


def test_deepsets_pools_mean_and_max_of_real_rows():
    net = encoder("deepsets")
    items = random_items(1, [4])
    h = net.item_mlp(items[0, :4, 1:])
    pooled = th.cat([h.mean(0), h.amax(0), th.tensor([0.4])])
    th.testing.assert_close(net(items), net.head(pooled.unsqueeze(0)))


def test_attention_attends_over_the_real_rows_only():
    net = encoder("attention")
    items = random_items(1, [4])
    h = net.item_mlp(items[:, :4, 1:])
    pooled, _ = net.attention(net.query, h, h, need_weights=False)
    expected = net.head(th.cat([pooled[:, 0], th.tensor([[0.4]])], dim=1))
    th.testing.assert_close(net(items), expected)


def observations(batch: int, counts: list[int]) -> th.Tensor:
    obs = th.randn(batch, OBS_DIM, generator=th.Generator().manual_seed(3))
    obs[:, SET_START : SET_START + N_ITEMS * ITEM_DIM] = random_items(batch, counts).flatten(1)
    return obs


def box(dim: int = OBS_DIM) -> gym.spaces.Box:
    return gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)


@pytest.mark.parametrize("kind", SET_KINDS)
def test_extractor_passes_the_rest_of_the_state_through(kind):
    extractor = StateWithObstacleSetExtractor(box(), SET_START, kind=kind, set_features=16)
    assert extractor.features_dim == OBS_DIM - N_ITEMS * ITEM_DIM + 16
    obs = observations(len(COUNTS), COUNTS)
    features = extractor(obs)
    assert features.shape == (len(COUNTS), extractor.features_dim)
    set_end = SET_START + N_ITEMS * ITEM_DIM
    rest = th.cat([obs[:, :SET_START], obs[:, set_end:]], dim=1)
    assert th.equal(features[:, : rest.shape[1]], rest)
    items = obs[:, SET_START:set_end].reshape(-1, N_ITEMS, ITEM_DIM)
    assert th.equal(features[:, rest.shape[1] :], extractor.encoder(items))


@pytest.mark.parametrize("kind", INVARIANT)
def test_gradient_reaches_the_item_mlp(kind):
    th.manual_seed(0)
    extractor = StateWithObstacleSetExtractor(box(), SET_START, kind=kind)
    extractor(observations(len(COUNTS), COUNTS)).square().sum().backward()
    for layer in (extractor.encoder.item_mlp[0], extractor.encoder.item_mlp[2]):
        assert layer.weight.grad is not None
        assert layer.weight.grad.abs().sum() > 0


class SetStateEnv(gym.Env):
    """State vectors with a well-formed obstacle block; short episodes, zero reward."""

    def __init__(self):
        self.observation_space = box()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._t = 0

    def _obs(self) -> np.ndarray:
        obs = self.np_random.standard_normal(OBS_DIM).astype(np.float32)
        count = int(self.np_random.integers(0, N_ITEMS + 1))
        block = random_items(1, [count], seed=int(self.np_random.integers(1 << 30)))
        obs[SET_START : SET_START + N_ITEMS * ITEM_DIM] = block.flatten().numpy()
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        return self._obs(), 0.0, False, self._t >= 8, {}


@pytest.mark.parametrize("kind", INVARIANT)
def test_policy_kwargs_build_a_td3_that_predicts_and_trains(kind):
    kwargs = set_encoder_policy_kwargs(SET_START, kind, set_features=16)
    model = TD3(
        "MlpPolicy",
        SetStateEnv(),
        policy_kwargs={**kwargs, "net_arch": [32, 32]},
        learning_starts=16,
        batch_size=8,
        train_freq=8,
        seed=0,
        device="cpu",
    )
    for net in (model.actor, model.critic, model.actor_target, model.critic_target):
        assert isinstance(net.features_extractor, StateWithObstacleSetExtractor)
        assert net.features_extractor.encoder.kind == kind
    assert model.actor.features_extractor is not model.critic.features_extractor
    before = model.critic.features_extractor.encoder.item_mlp[0].weight.detach().clone()
    model.learn(total_timesteps=32)
    after = model.critic.features_extractor.encoder.item_mlp[0].weight
    assert not th.equal(before, after)  # the critic's TD error trains its set encoder
    action, _ = model.predict(SetStateEnv().reset(seed=1)[0], deterministic=True)
    assert action.shape == (6,)
    assert np.isfinite(action).all()


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [
        ({"kind": "transformer"}, "kind='transformer' is not one of deepsets, attention, flat"),
        ({"n_items": 0}, "n_items"),
        ({"item_dim": 1}, "item_dim"),
        ({"set_features": 0}, "set_features"),
        ({"set_start": -1}, "set_start"),
        ({"set_start": OBS_DIM - N_ITEMS * ITEM_DIM + 1}, "set_start"),
    ],
)
def test_extractor_rejects_bad_arguments(kwargs, bad):
    args = {"set_start": SET_START, **kwargs}
    with pytest.raises(ValueError, match=bad):
        StateWithObstacleSetExtractor(box(), **args)


def test_extractor_rejects_a_non_flat_space():
    space = gym.spaces.Box(-1.0, 1.0, (OBS_DIM, 2), np.float32)
    with pytest.raises(ValueError, match="observation_space"):
        StateWithObstacleSetExtractor(space, SET_START)


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [
        ({"kind": "mean"}, "kind"),
        ({"n_items": -2}, "n_items"),
        ({"item_dim": 0}, "item_dim"),
        ({"set_features": -1}, "set_features"),
        ({"set_start": -5}, "set_start"),
    ],
)
def test_policy_kwargs_reject_bad_arguments(kwargs, bad):
    args = {"set_start": SET_START, "kind": "deepsets", **kwargs}
    with pytest.raises(ValueError, match=bad):
        set_encoder_policy_kwargs(**args)


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [({"hidden": 0}, "hidden"), ({"kind": "attention", "heads": 5}, "heads")],
)
def test_encoder_rejects_bad_widths(kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        ObstacleSetEncoder(**kwargs)


def test_encoder_rejects_a_wrongly_shaped_block():
    with pytest.raises(ValueError, match=r"items must be \(batch, 10, 9\)"):
        encoder("deepsets")(th.zeros(2, 9, ITEM_DIM))
