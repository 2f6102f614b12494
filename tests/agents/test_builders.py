import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.td3.policies import TD3Policy

from cfrs.agents import AgentConfig, RGBDExtractor, make_agent, replay_capacity, transition_bytes
from cfrs.agents.builders import available_memory_bytes, space_bytes
from cfrs.envs.cell_env import STATE_DIM
from tests.agents.fakes import FakeEnv, rgbd_space

ACTION = spaces.Box(-1.0, 1.0, (6,), np.float32)
STATE = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)


def test_transition_bytes_by_hand():
    # state: obs + next_obs 2 * 47 * 4, action 6 * 4, reward/done/timeout 3 * 4
    state47 = spaces.Box(-np.inf, np.inf, (47,), np.float32)
    assert transition_bytes(state47, ACTION) == 2 * 188 + 24 + 12 == 412
    # rgbd 64 x 64, three cameras: rgb 3*64*64*3 B, depth 3*64*64*2 B, joints 24 B, stage 12 B
    obs = 36_864 + 24_576 + 24 + 12
    assert space_bytes(rgbd_space(64, 64)) == obs
    assert transition_bytes(rgbd_space(64, 64), ACTION) == 2 * obs + 36 == 122_988
    assert transition_bytes(rgbd_space(84, 84), ACTION) == 211_788


def test_replay_capacity_numbers():
    # 50 % of 10 GB = 5e9 B; 5e9 // 122 988 = 40 654 (40 654 * 122 988 = 4 999 954 152)
    rgbd = replay_capacity(rgbd_space(64, 64), ACTION, available_bytes=10**10)
    assert rgbd == 40_654
    assert replay_capacity(
        rgbd_space(64, 64), ACTION, ram_fraction=0.25, available_bytes=10**10
    ) == (2_500_000_000 // 122_988)
    # the state obs is capped at 1e6 (5e9 // 412 = 12 135 922)
    assert replay_capacity(STATE, ACTION, available_bytes=10**10) == 1_000_000
    assert replay_capacity(STATE, ACTION, available_bytes=10**10, max_size=5000) == 5000
    with pytest.raises(ValueError, match="buffer_size"):
        replay_capacity(rgbd_space(64, 64), ACTION, available_bytes=100_000)
    assert available_memory_bytes() > 0


def test_table5_defaults_reach_sb3():
    model = make_agent(AgentConfig(buffer_size=100), FakeEnv())
    assert isinstance(model, DDPG)
    assert model.learning_rate == 0.003
    assert (model.gamma, model.tau, model.batch_size) == (0.99, 0.005, 64)
    assert model.buffer_size == 100
    assert model.train_freq.frequency == 1 and model.gradient_steps == -1
    assert isinstance(model.policy, TD3Policy)  # SB3's DDPG "MlpPolicy" is TD3Policy
    assert model.policy.actor.optimizer.param_groups[0]["lr"] == 0.003
    assert model.policy.critic.optimizer.param_groups[0]["lr"] == 0.003
    assert model.policy.critic.n_critics == 1  # DDPG: one Q(s, a)


@pytest.mark.parametrize(("algorithm", "cls"), [("ddpg", DDPG), ("td3", TD3), ("sac", SAC)])
def test_algorithms_and_policies(algorithm, cls):
    state = make_agent(AgentConfig(algorithm=algorithm, buffer_size=10), FakeEnv())
    assert isinstance(state, cls)
    assert type(state.policy).__name__ in ("MlpPolicy", "TD3Policy", "SACPolicy")
    image = make_agent(
        AgentConfig(algorithm=algorithm, buffer_size=10, features_dim=16, net_arch=(16,)),
        FakeEnv("rgbd", height=16, width=16),
    )
    assert type(image.policy).__name__ == "MultiInputPolicy"
    assert isinstance(image.actor.features_extractor, RGBDExtractor)
    assert image.actor.features_extractor.features_dim == 16


def test_auto_buffer_size_for_state_is_1e6():
    model = make_agent(AgentConfig(), FakeEnv())
    assert model.buffer_size == 1_000_000


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("algorithm", "ppo"),
        ("learning_rate", 0.0),
        ("gamma", 1.5),
        ("tau", 0.0),
        ("batch_size", 0),
        ("buffer_size", 0),
        ("epsilon", 1.2),
        ("ou_sigma", -0.1),
    ],
)
def test_bad_agent_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        AgentConfig(**{field: value})


def test_n_step_targets_reach_sb3():
    from stable_baselines3.common.buffers import NStepReplayBuffer

    one = make_agent(AgentConfig(algorithm="td3"), FakeEnv(), buffer_size=100)
    assert one.n_steps == 1 and not isinstance(one.replay_buffer, NStepReplayBuffer)
    model = make_agent(AgentConfig(algorithm="td3", n_steps=5), FakeEnv(), buffer_size=100)
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    assert model.replay_buffer.n_steps == 5 and model.replay_buffer.gamma == model.gamma == 0.99
    # a 3-step episode of rewards 1, 2, 4: the first transition's target sums all three
    buffer = model.replay_buffer
    obs = np.zeros((1, STATE_DIM), np.float32)
    for k, r in enumerate((1.0, 2.0, 4.0)):
        done = np.array([k == 2])
        buffer.add(obs, obs, np.zeros((1, 6), np.float32), np.array([r]), done, [{}])
    sample = buffer._get_samples(np.array([0]))
    assert float(sample.rewards[0, 0]) == pytest.approx(1 + 0.99 * 2 + 0.99**2 * 4)
    assert float(sample.dones[0, 0]) == 1.0  # the episode ended inside the window
    with pytest.raises(ValueError, match="n_steps"):
        make_agent(AgentConfig(n_steps=3), FakeEnv(obs_mode="rgbd"), buffer_size=10)
    with pytest.raises(ValueError, match="n_steps"):
        AgentConfig(n_steps=0)
