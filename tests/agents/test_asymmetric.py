"""`cfrs.agents.asymmetric`: the actor reads the images and never the state, the critic the
state and never the images; the config refuses what the builder cannot do."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from cfrs.agents import AgentConfig, make_agent
from cfrs.configuration import ConfigError
from cfrs.envs.cell_env import CRITIC_STATE_KEY, STATE_DIM
from cfrs.saved_runs.envs import env_kwargs
from cfrs.saved_runs.train_config import (
    TrainConfig,
    default_exp_name,
    learning_aids,
    run_exp_name,
)
from tests.agents.fakes import FakeEnv

ALGORITHMS = ["ddpg", "td3", "sac"]


def _asymmetric_env(rgb: bool = True) -> FakeEnv:
    """A FakeEnv whose rgbd space also holds the critic's state vector (as the cell env's
    does with critic_state=True)."""
    env = FakeEnv("rgbd", height=16, width=16, rgb=rgb)
    parts = dict(env.observation_space.spaces)
    parts[CRITIC_STATE_KEY] = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
    env.observation_space = spaces.Dict(parts)
    return env


def _model(algorithm: str, env=None, **kw):
    config = AgentConfig(
        algorithm=algorithm,
        asymmetric=True,
        net_arch=(32,),
        features_dim=32,
        device="cpu",
        seed=0,
        **kw,
    )
    return make_agent(config, env or _asymmetric_env(), buffer_size=50)


def _action_and_q(model, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic action and the critics' Q values of (obs, a fixed action)."""
    action, _ = model.predict(obs, deterministic=True)
    tensor, _ = model.policy.obs_to_tensor(obs)
    fixed = th.full((1, 6), 0.3)
    with th.no_grad():
        q = th.cat(model.policy.critic(tensor, fixed), dim=1).numpy()
    return action, q


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_the_actor_ignores_the_state_and_the_critic_reads_it(algorithm):
    env = _asymmetric_env()
    model = _model(algorithm, env)
    obs, _ = env.reset(seed=1)
    action, q = _action_and_q(model, obs)
    other = dict(obs, **{CRITIC_STATE_KEY: obs[CRITIC_STATE_KEY] + 5.0})
    other_action, other_q = _action_and_q(model, other)
    np.testing.assert_array_equal(other_action, action)  # bit for bit
    assert np.abs(other_q - q).min() > 1e-4  # every critic reads the state


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("key", ["rgb", "depth"])
def test_the_actor_reads_the_images_and_the_critic_does_not(algorithm, key):
    env = _asymmetric_env()
    model = _model(algorithm, env)
    obs, _ = env.reset(seed=2)
    action, q = _action_and_q(model, obs)
    image = obs[key].copy()
    image[0, :8, :8] = 255 if key == "rgb" else 4000  # a block of camera 0, much brighter/farther
    other_action, other_q = _action_and_q(model, dict(obs, **{key: image}))
    assert np.abs(other_action - action).max() > 1e-5
    np.testing.assert_array_equal(other_q, q)  # bit for bit


def test_the_networks_are_built_as_specified():
    model = _model("td3")
    policy = model.policy
    for critic in (policy.critic, policy.critic_target):
        assert critic.features_extractor.features_dim == STATE_DIM
        assert not list(critic.features_extractor.parameters())  # the state as it is
    for actor in (policy.actor, policy.actor_target):
        assert CRITIC_STATE_KEY not in actor.features_extractor._observation_space.spaces
    assert policy.actor.features_extractor is not policy.critic.features_extractor


@pytest.mark.parametrize("algorithm", ["td3", "sac"])
def test_a_few_updates_train_both_networks(algorithm):
    model = _model(algorithm, learning_starts=8, batch_size=4)
    actor_before = [p.detach().clone() for p in model.policy.actor.parameters()]
    critic_before = [p.detach().clone() for p in model.policy.critic.parameters()]
    model.learn(total_timesteps=16)
    assert model.replay_buffer.observations[CRITIC_STATE_KEY].shape[-1] == STATE_DIM
    for before, network in (
        (actor_before, model.policy.actor),
        (critic_before, model.policy.critic),
    ):
        after = network.parameters()
        assert any(not th.equal(a, b) for a, b in zip(before, after, strict=True))


def test_the_builder_refuses_an_observation_without_the_state():
    with pytest.raises(ValueError, match="asymmetric"):
        _model("td3", env=FakeEnv("rgbd", height=16, width=16))
    with pytest.raises(ValueError, match="asymmetric"):
        _model("td3", env=FakeEnv("state"))
    with pytest.raises(ConfigError, match="asymmetric"):
        AgentConfig(asymmetric=True, library="sbx")


@pytest.mark.parametrize(
    "values",
    [
        {},  # obs_mode state
        {"library": "sbx"},
        {"obs_mode": "rgbd", "library": "sbx"},
    ],
)
def test_bad_configs_name_asymmetric(values):
    with pytest.raises(ConfigError, match=r"^asymmetric: "):
        TrainConfig(asymmetric=True, **values)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_an_asymmetric_run_names_its_learning_aid(algorithm):
    config = TrainConfig(obs_mode="rgbd", image_size=16, algorithm=algorithm, asymmetric=True)
    assert learning_aids(config) == ["asymcritic"]
    assert default_exp_name(config) == f"{algorithm}_cfrs_rgbd_asymcritic"
    assert run_exp_name(dataclasses.replace(config, exp_name="mine")) == "mine_asymcritic"
    assert env_kwargs(config)["critic_state"] is True
    plain = TrainConfig(obs_mode="rgbd", image_size=16, algorithm=algorithm)
    assert learning_aids(plain) == [] and "critic_state" not in env_kwargs(plain)
