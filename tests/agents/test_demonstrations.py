"""`cfrs.agents.demonstrations`: scripted demonstrations and the Q-filtered cloning term."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG, SAC, TD3

import cfrs.envs  # noqa: F401  (registers the env ids)
from cfrs.agents import AgentConfig, make_agent
from cfrs.agents import demonstrations as D
from cfrs.envs.cell_env import STATE_DIM
from tests.agents.fakes import FakeEnv


@pytest.fixture(scope="module")
def reach_demos():
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=3)
    try:
        transitions, successes = D.record_demonstrations(env, 2)
    finally:
        env.close()
    return transitions, successes


def test_scripted_demonstrations_succeed_and_replay_exactly(reach_demos):
    transitions, successes = reach_demos
    assert successes == 2
    ends = [i for i, t in enumerate(transitions) if t["terminated"]]
    assert len(ends) == 2 and ends[-1] == len(transitions) - 1
    assert 20 <= len(transitions) <= 200  # a scripted reach takes ~46 steps
    actions = np.stack([t["action"] for t in transitions])
    assert np.array_equal(actions, np.stack([t["label"] for t in transitions]))  # no noise
    assert actions.dtype == np.float32 and np.all(np.abs(actions) <= 1.0)
    assert np.abs(actions).max() > 0.5  # the arm really moves
    # the stored rewards are the env's own: replaying the actions gives them back exactly
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=3)
    try:
        obs, _ = env.reset(seed=D.DEMO_SEED_BASE)
        first = transitions[: ends[0] + 1]
        assert np.array_equal(obs, first[0]["obs"])
        for t in first:
            nxt, reward, terminated, _, info = env.unwrapped.step_joints(t["action"])
            assert reward == pytest.approx(t["reward"], abs=1e-9)
            assert np.array_equal(nxt, t["next_obs"])
        assert terminated and info["is_success"]
    finally:
        env.close()


def test_noisy_demonstrations_label_the_correction_and_repeat_exactly():
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=3)
    try:
        first, ok = D.record_demonstrations(env, 1, noise=0.3)
        again, _ = D.record_demonstrations(env, 1, noise=0.3)
        with pytest.raises(D.DemonstrationError, match="noise"):
            D.record_demonstrations(env, 1, noise=-0.1)
    finally:
        env.close()
    assert ok == 1  # the controller still gets there: it re-commands its plan every step
    executed = np.stack([t["action"] for t in first])
    labels = np.stack([t["label"] for t in first])
    assert np.all(np.abs(executed) <= 1.0) and np.all(np.abs(labels) <= 1.0)
    spread = np.std(executed - labels)
    assert 0.15 < spread < 0.35  # noise of std 0.3, a little less after clipping
    assert np.array_equal(executed, np.stack([t["action"] for t in again]))  # seeded


def test_demonstrations_refuse_twist_actions():
    env = gym.make("cfrs/TextileReach-v0", action_mode="tcp")
    try:
        with pytest.raises(D.DemonstrationError, match="action_mode"):
            D.record_demonstrations(env, 1)
    finally:
        env.close()


def test_with_demonstrations_wraps_td3_and_ddpg_only():
    td3 = D.with_demonstrations(TD3)
    assert issubclass(td3, TD3) and issubclass(td3, D.DemonstrationLearner)
    assert D.with_demonstrations(TD3) is td3  # one class per base
    assert issubclass(D.with_demonstrations(DDPG), DDPG)
    with pytest.raises(ValueError, match="ddpg or td3"):
        D.with_demonstrations(SAC)
    with pytest.raises(ValueError, match="sac"):
        AgentConfig(algorithm="sac", demo_episodes=3)


def _model(algorithm: str = "td3", **kw):
    config = AgentConfig(
        algorithm=algorithm, demo_episodes=1, net_arch=(32, 32), learning_starts=0, **kw
    )
    return make_agent(config, FakeEnv(), buffer_size=500)


def _transitions(n: int, action: float, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        out.append(
            dict(
                obs=rng.normal(size=STATE_DIM).astype(np.float32),
                next_obs=rng.normal(size=STATE_DIM).astype(np.float32),
                action=np.full(6, action, np.float32),
                label=np.full(6, action, np.float32),
                reward=1.0,
                terminated=i == n - 1,
                truncated=False,
            )
        )
    return out


def _replay_batch(n: int):
    """What `_cloning_loss` reads of a replay batch: its size (demonstrations bring their
    own states)."""
    return SimpleNamespace(actions=th.zeros(n, 6))


def test_q_filter_clones_only_where_the_critic_prefers_the_demonstration():
    model = _model(demo_q_filter=True, demo_bc_weight=0.7)
    assert model.demo_q_filter and model.demo_bc_weight == 0.7  # from the AgentConfig
    # a known critic: Q(s, a) = -||a - 0.5||^2, best at a = 0.5 everywhere
    model.critic.q1_forward = lambda obs, act: -((act - 0.5) ** 2).sum(dim=1, keepdim=True)
    with th.no_grad():
        for p in model.actor.parameters():
            p.zero_()  # pi(s) = tanh(0) = 0 for every state

    model.demo_buffer = D.demonstration_buffer(model, _transitions(64, action=0.5))
    loss, kept = model._cloning_loss(_replay_batch(32), None)
    assert kept == 1.0  # Q(0.5) = 0 > Q(0) = -1.5
    assert loss.item() == pytest.approx(6 * 0.25)  # ||0 - 0.5||^2 summed over 6 joints

    model.demo_buffer = D.demonstration_buffer(model, _transitions(64, action=-0.9))
    loss, kept = model._cloning_loss(_replay_batch(32), None)
    assert kept == 0.0 and loss.item() == 0.0  # Q(-0.9) = -11.76 < Q(0): not cloned

    model.demo_q_filter = False  # the default: every demonstration is cloned
    loss, kept = model._cloning_loss(_replay_batch(32), None)
    assert kept == 1.0 and loss.item() == pytest.approx(6 * 0.81)


def _actor_error_after_training(bc_weight: float) -> tuple[float, float]:
    """Actor's squared distance to the demonstrated action before and after 400 updates."""
    from stable_baselines3.common.logger import configure

    model = _model(learning_rate=3e-3)
    model.set_logger(configure(None, []))
    demos = _transitions(200, action=0.6)
    D.fill_buffer(model.replay_buffer, demos)
    model.demo_buffer = D.demonstration_buffer(model, demos)
    model.demo_bc_weight = bc_weight
    obs = th.as_tensor(np.stack([t["obs"] for t in demos[:50]]))

    def error() -> float:
        with th.no_grad():
            return float(((model.actor(obs) - 0.6) ** 2).sum(dim=1).mean())

    before = error()
    model.train(gradient_steps=400, batch_size=32)
    return before, error()


def test_cloning_term_pulls_the_actor_onto_the_demonstrations():
    before, cloned = _actor_error_after_training(bc_weight=50.0)
    _, unguided = _actor_error_after_training(bc_weight=0.0)
    assert cloned < 0.3 * before
    assert cloned < 0.3 * unguided  # it is the cloning term that does it


def test_plain_update_without_demonstrations_still_trains():
    from stable_baselines3.common.logger import configure

    model = _model()
    model.set_logger(configure(None, []))
    D.fill_buffer(model.replay_buffer, _transitions(40, action=0.2))
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.train(gradient_steps=4, batch_size=16)  # demo_buffer is None: TD3's own loss
    assert any(not th.equal(a, b) for a, b in zip(before, model.actor.parameters(), strict=True))


def test_ddpg_variant_keeps_ddpg_settings():
    model = _model("ddpg")
    assert type(model).__name__ == "DDPGFromDemonstrations"
    assert model.policy_delay == 1 and model.target_noise_clip == 0.0  # SB3: noise clipped to 0
    assert len(model.critic.q_networks) == 1


def test_fill_buffer_stores_transitions_in_order(reach_demos):
    transitions, _ = reach_demos
    env = gym.make("cfrs/TextileReach-v0")
    model = make_agent(
        AgentConfig(algorithm="td3", demo_episodes=2, net_arch=(16,)), env, buffer_size=1000
    )
    assert D.fill_buffer(model.replay_buffer, transitions) == len(transitions)
    assert model.replay_buffer.size() == len(transitions)
    stored = model.replay_buffer.actions[: len(transitions), 0]
    assert np.array_equal(stored, np.stack([t["action"] for t in transitions]))
    assert np.array_equal(
        model.replay_buffer.dones[: len(transitions), 0],
        np.array([t["terminated"] for t in transitions], dtype=np.float32),
    )
    env.close()


def test_callback_records_and_skips_a_restored_buffer():
    model = _model()
    demos_env_calls = []

    def make_env():
        demos_env_calls.append(1)
        return gym.make("cfrs/TextileReach-v0")

    callback = D.DemonstrationCallback(make_env, episodes=1)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    callback.init_callback(model)
    D.fill_buffer(model.replay_buffer, _transitions(7, action=0.1))  # as if restored
    callback.on_training_start({}, {})
    assert demos_env_calls == [1] and callback.successes == 1
    assert model.replay_buffer.size() == 7  # restored buffer: not added twice
    assert model.demo_buffer.size() == callback.transitions > 20

    fresh = _model()  # a new run: the buffer starts with the demonstrations
    callback = D.DemonstrationCallback(make_env, episodes=1)
    fresh.set_logger(configure(None, []))
    callback.init_callback(fresh)
    callback.on_training_start({}, {})
    assert fresh.replay_buffer.size() == callback.transitions == fresh.demo_buffer.size()


def test_image_demonstrations_fill_dict_buffers():
    env = gym.make(
        "cfrs/TextileReach-v0",
        obs_mode="rgbd",
        camera_width=16,
        camera_height=16,
        renderer="raycast",
        max_episode_steps=200,
    )
    try:
        transitions, successes = D.record_demonstrations(env, 1, noise=0.3)
        config = AgentConfig(algorithm="td3", demo_episodes=1, net_arch=(16,), features_dim=16)
        model = make_agent(config, env, buffer_size=len(transitions) + 5)
    finally:
        env.close()
    assert successes == 1 and set(transitions[0]["obs"]) == {"depth", "joints", "stage", "route"}
    assert D.fill_buffer(model.replay_buffer, transitions) == len(transitions)
    depth = np.stack([t["obs"]["depth"] for t in transitions])
    assert np.array_equal(model.replay_buffer.observations["depth"][: len(transitions), 0], depth)
    demo = D.demonstration_buffer(model, transitions).sample(8)
    assert demo.observations["depth"].shape == (8, 3, 16, 16)
    labels = th.as_tensor(np.stack([t["label"] for t in transitions]))
    # every sampled action is one of the clean labels, not an executed (noisy) action
    assert all(th.isclose(labels, a).all(dim=1).any() for a in demo.actions)


def test_demonstrations_keep_to_the_time_limit():
    env = gym.make("cfrs/TextileReach-v0", max_episode_steps=10)  # a scripted reach needs ~46
    try:
        with pytest.raises(D.DemonstrationError, match="none of 1"):
            D.record_demonstrations(env, 1)
    finally:
        env.close()


def test_cloning_weight_decays_linearly_to_zero_and_then_stops_cloning():
    from stable_baselines3.common.logger import configure

    model = _model(demo_bc_weight=2.0, demo_bc_decay_steps=1000)
    assert model.demo_bc_decay_steps == 1000  # from the AgentConfig
    model.set_logger(configure(None, []))
    D.fill_buffer(model.replay_buffer, _transitions(40, action=0.2))
    model.demo_buffer = D.demonstration_buffer(model, _transitions(40, action=0.6))
    for steps, weight in ((0, 2.0), (250, 1.5), (1000, 0.0), (5000, 0.0)):
        model.num_timesteps = steps
        assert model.cloning_weight() == pytest.approx(weight)
    model.num_timesteps = 250
    model.train(gradient_steps=2, batch_size=8)
    assert "train/bc_loss" in model.logger.name_to_value
    model.logger.name_to_value.clear()
    model.num_timesteps = 1000
    model.train(gradient_steps=2, batch_size=8)
    assert model.logger.name_to_value["train/bc_weight"] == 0.0
    assert "train/bc_loss" not in model.logger.name_to_value  # no cloning term any more
    model.demo_bc_decay_steps = 0
    assert model.cloning_weight() == 2.0  # 0: constant
