import math
from types import SimpleNamespace

import numpy as np
import pytest
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import (
    NormalActionNoise,
    OrnsteinUhlenbeckActionNoise,
    VectorizedActionNoise,
)

from cfrs.agents import AgentConfig, EpsilonDecay, NoiseScheduleCallback, ScaledNoise, make_agent
from cfrs.agents.noise import ou_noise, scaled_noises
from tests.agents.fakes import FakeEnv


@pytest.mark.parametrize("algorithm", ["ddpg", "td3"])
def test_table5_ou_parameters_reach_sb3(algorithm):
    config = AgentConfig(algorithm=algorithm, ou_sigma=0.3, buffer_size=100)
    model = make_agent(config, FakeEnv())
    noise = model.action_noise
    assert isinstance(noise, ScaledNoise)
    base = noise.base
    assert isinstance(base, OrnsteinUhlenbeckActionNoise)
    assert base._theta == 0.2  # Table 5; SB3's default is 0.15
    np.testing.assert_array_equal(base._mu, np.zeros(6))
    np.testing.assert_array_equal(base._sigma, np.full(6, 0.3))
    assert base._dt == 1.0


def test_sac_has_no_action_noise():
    model = make_agent(AgentConfig(algorithm="sac", buffer_size=100), FakeEnv())
    assert model.action_noise is None


def test_ou_step_matches_the_recursion():
    noise = ou_noise(6, sigma=0.2, theta=0.2)
    np.random.seed(3)  # noqa: NPY002  (SB3 noise draws from the global RNG)
    x1, x2 = noise(), noise()
    np.random.seed(3)  # noqa: NPY002  (SB3 noise draws from the global RNG)
    n1, n2 = np.random.normal(size=6), np.random.normal(size=6)  # noqa: NPY002
    np.testing.assert_allclose(x1, 0.2 * n1)  # x0 = 0: x1 = sigma sqrt(dt) n1
    np.testing.assert_allclose(x2, x1 + 0.2 * (0.0 - x1) + 0.2 * n2)


def test_epsilon_schedule_numbers():
    schedule = EpsilonDecay(0.9, 40_000)
    assert schedule(0) == 1.0
    assert schedule(40_000) == pytest.approx(0.9)
    assert schedule(20_000) == pytest.approx(math.sqrt(0.9))
    assert schedule(400_000) == pytest.approx(0.3486784401)  # 0.9 ** 10
    assert EpsilonDecay(1.0, 10)(10**9) == 1.0
    with pytest.raises(ValueError, match="epsilon"):
        EpsilonDecay(0.0, 10)
    with pytest.raises(ValueError, match="decay_steps"):
        EpsilonDecay(0.9, 0)


def test_scaled_noise_scales_the_base_sample():
    base = NormalActionNoise(np.zeros(6), np.ones(6))
    noise = ScaledNoise(base, scale=0.25)
    np.random.seed(0)  # noqa: NPY002  (SB3 noise draws from the global RNG)
    a = noise()
    np.random.seed(0)  # noqa: NPY002  (SB3 noise draws from the global RNG)
    b = base()
    np.testing.assert_allclose(a, 0.25 * b)


def test_schedule_callback_sets_scale_inside_vectorized_noise():
    vec = VectorizedActionNoise(ScaledNoise(ou_noise(6)), n_envs=3)
    callback = NoiseScheduleCallback(EpsilonDecay(0.9, 1000))
    logger = Logger(None, [])
    callback.model = SimpleNamespace(action_noise=vec, num_timesteps=2000, logger=logger)
    assert callback.on_step()
    assert logger.name_to_value["charts/noise_scale"] == pytest.approx(0.81)
    scales = [n.scale for n in scaled_noises(vec)]
    assert scales == pytest.approx([0.81] * 3)
    assert callback.scale == pytest.approx(0.81)
