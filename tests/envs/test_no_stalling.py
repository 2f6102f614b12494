"""No reward pays stalling: for every reward system and segment, standing still returns less
than the scripted controller's successful episode."""

import gymnasium as gym
import numpy as np
import pytest

import cfrs.envs  # noqa: F401
from cfrs.envs import ENV_IDS
from cfrs.envs.scripted import ScriptedPolicy


def rollout(env, seed, policy=None, max_steps=None):
    obs, _ = env.reset(seed=seed)
    if policy is not None:
        policy.reset()
    rewards, done, info = [], False, {}
    while not done and (max_steps is None or len(rewards) < max_steps):
        action = np.zeros(6, np.float32) if policy is None else policy(obs)
        obs, r, term, trunc, info = env.step(action)
        rewards.append(r)
        done = term or trunc
    return np.array(rewards), info


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("reward", ["urs", "ufrs", "cfrs"])
def test_standing_still_never_earns(env_id, reward):
    """Standing still earns nothing that grows with time (potential shaping with gamma = 1:
    k (G' - G) telescopes; only the arm's first settling, a fraction of a millimetre with the
    spool's weight, moves G), while the scripted success earns > 1: no stall can beat it."""
    env = gym.make(env_id, reward=reward, n_obstacles=5)
    scripted, info = rollout(env, 7, ScriptedPolicy(env.unwrapped))
    assert info["is_success"] and scripted.sum() > 1.0
    still, info = rollout(env, 7, max_steps=100)
    assert np.abs(still[20:]).max() < 1e-9 and not info["collision"]
    assert abs(still.sum()) < 0.01
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("reward", ["urs", "ufrs", "cfrs"])
@pytest.mark.parametrize("shaping", ["potential", "offset"])
def test_standing_still_for_the_whole_episode(env_id, reward, shaping):
    from cfrs.rewards import RewardConfig

    env = gym.make(
        env_id,
        reward=reward,
        n_obstacles=5,
        reward_config=RewardConfig(kind=reward, shaping=shaping),
    )
    scripted, info = rollout(env, 7, ScriptedPolicy(env.unwrapped))
    assert info["is_success"]
    still, info = rollout(env, 7)
    assert len(still) == 2000 and not info["is_success"] and not info["collision"]
    assert still.sum() < scripted.sum() - 1.0
    env.close()
