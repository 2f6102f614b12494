"""Exploration noise of Table 5: Ornstein-Uhlenbeck noise scaled by the exploring factor.

Table 5 lists "Explore noise: OU noise (mu = 0, theta = 0.2)" and "Exploring factor
epsilon = 0.9" without saying how epsilon is used. This project reads epsilon as a decay
factor of the noise scale (the usual DDPG practice of shrinking the exploration noise as
training goes on):

    scale(t) = epsilon ** (t / decay_steps),   action = clip(A(s) + scale(t) * x_t, -1, 1)

where t is the env-step counter (SB3's ``num_timesteps``, so a resumed run continues the
schedule where it stopped) and x_t is the OU process

    x_{t+1} = x_t + theta (mu - x_t) dt + sigma sqrt(dt) N(0, 1),   mu = 0, theta = 0.2, dt = 1

(SB3's `OrnsteinUhlenbeckActionNoise`, whose default theta of 0.15 is overridden). With the
defaults the noise scale falls by a factor epsilon = 0.9 every `decay_steps` = 40 000 env
steps: 0.35 of its start after the paper's 400 k iterations. ``epsilon = 1`` turns the decay
off. The other reading (epsilon as the probability of adding noise to an action) is not used;
it would make 10 % of a run's actions noise-free from the first step on.

The scale lives in `ScaledNoise`; `NoiseScheduleCallback` sets it from the step counter before
each env step, also inside SB3's `VectorizedActionNoise` (one noise process per env).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import (
    ActionNoise,
    OrnsteinUhlenbeckActionNoise,
    VectorizedActionNoise,
)

OU_MU = 0.0
"""Table 5: mean of the OU process."""
OU_THETA = 0.2
"""Table 5: mean-reversion rate of the OU process (SB3's default is 0.15)."""
OU_SIGMA = 0.2
"""Diffusion of the OU process, per unit of the normalised [-1, 1] action (the paper gives none)."""
OU_DT = 1.0
"""Time step of the OU process, in env steps."""
EPSILON = 0.9
"""Table 5's exploring factor."""
EPSILON_DECAY_STEPS = 40_000
"""Env steps over which the noise scale falls by one factor of epsilon."""


def ou_noise(
    n_actions: int, sigma: float = OU_SIGMA, theta: float = OU_THETA, mu: float = OU_MU
) -> OrnsteinUhlenbeckActionNoise:
    """SB3's OU noise with Table 5's parameters (mu = 0, theta = 0.2, dt = 1)."""
    if n_actions < 1:
        raise ValueError(f"n_actions must be >= 1, got {n_actions}")
    if sigma < 0 or theta < 0:
        raise ValueError(f"OU sigma and theta must be >= 0, got sigma={sigma}, theta={theta}")
    return OrnsteinUhlenbeckActionNoise(
        mean=np.full(n_actions, mu, dtype=np.float64),
        sigma=np.full(n_actions, sigma, dtype=np.float64),
        theta=theta,
        dt=OU_DT,
    )


@dataclass(frozen=True)
class EpsilonDecay:
    """The noise-scale schedule ``epsilon ** (step / decay_steps)``."""

    epsilon: float = EPSILON
    """Factor by which the scale falls every `decay_steps` env steps, in (0, 1]."""
    decay_steps: int = EPSILON_DECAY_STEPS
    """Env steps per factor of epsilon (> 0)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.epsilon <= 1.0:
            raise ValueError(f"epsilon must be in (0, 1], got {self.epsilon}")
        if self.decay_steps <= 0:
            raise ValueError(f"epsilon decay_steps must be > 0, got {self.decay_steps}")

    def __call__(self, step: int | np.ndarray) -> float | np.ndarray:
        return self.epsilon ** (np.asarray(step, dtype=float) / self.decay_steps)


class ScaledNoise(ActionNoise):
    """An action noise multiplied by `scale` (which `NoiseScheduleCallback` sets)."""

    def __init__(self, base: ActionNoise, scale: float = 1.0):
        super().__init__()
        self.base = base
        self.scale = float(scale)

    def __call__(self) -> np.ndarray:
        return self.scale * self.base()

    def reset(self) -> None:
        self.base.reset()

    def __repr__(self) -> str:
        return f"ScaledNoise({self.base!r}, scale={self.scale:.4g})"


def scaled_noises(noise: ActionNoise | None) -> Iterator[ScaledNoise]:
    """Every `ScaledNoise` in `noise`, looking inside SB3's `VectorizedActionNoise`."""
    if isinstance(noise, ScaledNoise):
        yield noise
    elif isinstance(noise, VectorizedActionNoise):
        for inner in noise.noises:
            yield from scaled_noises(inner)


class NoiseScheduleCallback(BaseCallback):
    """Sets the scale of the model's `ScaledNoise` from ``schedule(num_timesteps)``.

    SB3 calls ``on_step`` after each env step, so the scale for step t + 1 is set from t.
    """

    def __init__(self, schedule: EpsilonDecay):
        super().__init__()
        self.schedule = schedule
        self.scale = 1.0

    def _apply(self) -> None:
        self.scale = float(self.schedule(self.num_timesteps))
        for noise in scaled_noises(self.model.action_noise):
            noise.scale = self.scale

    def _on_training_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        self._apply()
        self.logger.record("charts/noise_scale", self.scale)
        return True
