"""Cheap stand-ins for the cell env with its exact spaces (no MuJoCo), for agent unit tests."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cfrs.envs.cell_env import STATE_DIM


def rgbd_space(height: int = 24, width: int = 32, rgb: bool = True) -> spaces.Dict:
    """The cell env's ``obs_mode="rgbd"`` space (see `cfrs.envs.cell_env`)."""
    parts: dict[str, spaces.Space] = {}
    if rgb:
        parts["rgb"] = spaces.Box(0, 255, (3, height, width, 3), np.uint8)
    parts["depth"] = spaces.Box(0, np.iinfo(np.uint16).max, (3, height, width), np.uint16)
    parts["joints"] = spaces.Box(-2 * math.pi, 2 * math.pi, (6,), np.float32)
    parts["stage"] = spaces.Box(0.0, 1.0, (3,), np.float32)
    return spaces.Dict(parts)


class FakeEnv(gym.Env):
    """Random observations of the cell env's spaces; episodes of `length` steps."""

    def __init__(self, obs_mode: str = "state", length: int = 20, **space_kwargs):
        self.observation_space = (
            spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
            if obs_mode == "state"
            else rgbd_space(**space_kwargs)
        )
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.length = length
        self._t = 0

    def _obs(self):
        if isinstance(self.observation_space, spaces.Dict):
            obs = {}
            for key, space in self.observation_space.spaces.items():
                if key == "depth":  # millimetres, including invalid zeros and far readings
                    obs[key] = self.np_random.integers(0, 6000, space.shape).astype(np.uint16)
                elif key == "rgb":
                    obs[key] = self.np_random.integers(0, 256, space.shape).astype(np.uint8)
                else:
                    obs[key] = self.np_random.uniform(-1, 1, space.shape).astype(np.float32)
            return obs
        return self.np_random.normal(size=STATE_DIM).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        reward = -float(np.sum(np.square(action)))
        return self._obs(), reward, False, self._t >= self.length, {}
