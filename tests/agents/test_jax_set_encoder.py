"""The flax DeepSets encoder of the obstacle set (SBX), checked against the torch one."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch as th

from cfrs.agents.builders import AgentConfig, make_agent
from cfrs.agents.jax_set_encoder import ObstacleSetFeatures, SetEncoderTD3Policy
from cfrs.agents.set_encoder import ObstacleSetEncoder
from cfrs.configuration import ConfigError
from cfrs.envs.cell_env import state_layout
from cfrs.saved_runs.train_config import TrainConfig

N_ITEMS, ITEM_DIM, SET_START, REST_AFTER = 10, 9, 20, 5
DIM = SET_START + N_ITEMS * ITEM_DIM + REST_AFTER
COUNTS = [10, 7, 3, 1, 0]


def states(counts: list[int], seed: int = 0) -> np.ndarray:
    """Flat states whose block holds ``counts[b]`` real rows first, zero padding after."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(len(counts), DIM)).astype(np.float32)
    rows = np.zeros((len(counts), N_ITEMS, ITEM_DIM), np.float32)
    for b, count in enumerate(counts):
        rows[b, :count, 0] = 1.0
        rows[b, :count, 1:] = rng.uniform(-1, 1, (count, ITEM_DIM - 1))
    x[:, SET_START : SET_START + N_ITEMS * ITEM_DIM] = rows.reshape(len(counts), -1)
    return x


def block(x: np.ndarray) -> np.ndarray:
    return x[:, SET_START : SET_START + N_ITEMS * ITEM_DIM].reshape(len(x), N_ITEMS, ITEM_DIM)


@pytest.fixture(scope="module")
def features():
    """The module with its gate opened (a fresh one's gate is 0: see the test below)."""
    module = ObstacleSetFeatures(SET_START, N_ITEMS, ITEM_DIM, out_dim=16)
    params = module.init(jax.random.PRNGKey(3), jnp.zeros((1, DIM)))
    params = {"params": {**params["params"], "gate": jnp.asarray(0.7)}}
    return lambda x: np.asarray(module.apply(params, jnp.asarray(x)))


def test_a_fresh_encoder_is_silent_and_its_gate_gets_a_gradient():
    """ReZero start: the set features are 0 until the gate moves, and the gate's gradient is
    not 0, so it can."""
    module = ObstacleSetFeatures(SET_START, N_ITEMS, ITEM_DIM, out_dim=16)
    x = jnp.asarray(states(COUNTS))
    params = module.init(jax.random.PRNGKey(3), x)
    assert float(params["params"]["gate"]) == 0.0
    np.testing.assert_array_equal(np.asarray(module.apply(params, x))[:, -16:], 0.0)
    grad = jax.grad(lambda p: module.apply(p, x)[:, -16:].sum())(params)
    assert float(grad["params"]["gate"]) > 0.0


def test_the_rest_of_the_state_passes_through(features):
    x = states(COUNTS)
    out = features(x)
    assert out.shape == (len(COUNTS), DIM - N_ITEMS * ITEM_DIM + 16)
    rest = np.concatenate([x[:, :SET_START], x[:, SET_START + N_ITEMS * ITEM_DIM :]], 1)
    np.testing.assert_array_equal(out[:, : rest.shape[1]], rest)


def test_row_order_and_padding_contents_do_not_reach_the_features(features):
    x = states(COUNTS)
    out = features(x)
    rng = np.random.default_rng(1)
    shuffled = x.copy()
    for b in range(len(x)):
        rows = block(x)[b][rng.permutation(N_ITEMS)]  # real rows scattered among padding
        rows[rows[:, 0] < 0.5, 1:] = rng.normal(size=(int((rows[:, 0] < 0.5).sum()), 8)) * 50
        rows[rows[:, 0] < 0.5, 3] = np.nan  # what a padding row holds cannot reach the output
        shuffled[b, SET_START : SET_START + N_ITEMS * ITEM_DIM] = rows.ravel()
    np.testing.assert_allclose(features(shuffled), out, atol=1e-5)
    # The features do depend on the obstacles: moving one real row changes them.
    moved = x.copy()
    moved[0, SET_START + 1] += 0.3
    assert np.abs(features(moved)[0] - out[0]).max() > 1e-4


def test_agrees_with_the_torch_deepsets_encoder_given_its_weights():
    """The same architecture as `cfrs.agents.set_encoder` (SB3): copy the torch weights into
    the flax module and the features agree, empty sets included."""
    th.manual_seed(0)
    torch_net = ObstacleSetEncoder(N_ITEMS, ITEM_DIM, "deepsets", out_dim=16, hidden=64)
    dense = [torch_net.item_mlp[0], torch_net.item_mlp[2], torch_net.head[0]]
    params = {
        "params": {
            f"Dense_{i}": {
                "kernel": jnp.asarray(layer.weight.detach().numpy().T),
                "bias": jnp.asarray(layer.bias.detach().numpy()),
            }
            for i, layer in enumerate(dense)
        }
        | {"gate": jnp.asarray(1.0)}
    }
    module = ObstacleSetFeatures(SET_START, N_ITEMS, ITEM_DIM, out_dim=16)
    x = states(COUNTS, seed=4)
    ours = np.asarray(module.apply(params, jnp.asarray(x)))[:, -16:]
    with th.no_grad():
        theirs = torch_net(th.as_tensor(block(x))).numpy()
    np.testing.assert_allclose(ours, theirs, atol=1e-5)
    assert np.abs(theirs).max() > 1e-3  # not all dead units


def cluttered_env():
    return gym.make("cfrs/ClutteredReach-v0", obstacles="all", phase_goals=True, n_obstacles=4)


def test_an_sbx_learner_with_the_encoder_trains_and_restores():
    from cfrs.agents.jax_checkpoints import load_leaves, model_leaves

    env = cluttered_env()
    config = AgentConfig(
        algorithm="td3",
        library="sbx",
        set_encoder="deepsets",
        learning_starts=32,
        batch_size=32,
        buffer_size=500,
        net_arch=(32, 32),
        actor_hidden_fields=("phase", "route_phase"),
    )
    model = make_agent(config, env)
    assert isinstance(model.policy, SetEncoderTD3Policy)
    obs, _ = env.reset(seed=5)
    before = model.predict(obs, deterministic=True)[0]
    model.learn(64)
    after = model.predict(obs, deterministic=True)[0]
    assert np.abs(after - before).max() > 1e-6  # the updates reached the actor
    # Swapping two obstacle rows leaves the action alone: the actor sees a set.
    layout = state_layout("all")["obstacle_set"]
    swapped = obs.copy()
    rows = swapped[layout].reshape(N_ITEMS, ITEM_DIM)
    rows[[0, 1]] = rows[[1, 0]]
    swapped[layout] = rows.ravel()
    np.testing.assert_allclose(model.predict(swapped, deterministic=True)[0], after, atol=1e-5)
    fresh = make_agent(config, env)
    load_leaves(fresh, model_leaves(model))
    np.testing.assert_array_equal(fresh.predict(obs, deterministic=True)[0], after)


def test_the_actor_must_read_the_whole_obstacle_set():
    config = AgentConfig(
        algorithm="td3",
        library="sbx",
        set_encoder="deepsets",
        buffer_size=100,
        actor_hidden_fields=("obstacle_set",),
    )
    with pytest.raises(ConfigError, match="whole obstacle_set"):
        make_agent(config, cluttered_env())


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"set_encoder": "attention"}, "torch encoder"),
        ({"set_encoder": "deepsets", "algorithm": "sac"}, "td3 or ddpg"),
        ({"set_encoder": "deepsets", "actor_squash_penalty": 0.1}, "choose one"),
    ],
)
def test_agent_config_errors_name_the_setting(changes, message):
    with pytest.raises(ConfigError, match=message):
        AgentConfig(library="sbx", **{"algorithm": "td3", **changes})


def test_train_config_takes_deepsets_on_sbx_only_with_the_obstacle_set():
    base = dict(env_id="cfrs/ClutteredReach-v0", library="sbx", set_encoder="deepsets")
    TrainConfig(obstacles="all", **base)
    with pytest.raises(ConfigError, match="set_encoder"):
        TrainConfig(obstacles="nearest", **base)
    with pytest.raises(ConfigError, match="set_encoder"):
        TrainConfig(obstacles="all", **{**base, "set_encoder": "attention"})
