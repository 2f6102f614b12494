"""Feature extractor of the end-to-end agent: three RGB-D cameras plus the joint angles.

The env's ``obs_mode="rgbd"`` observation (`cfrs.envs.cell_env`) is a Dict of

=========  ==================  ========  ==============================================
key        shape               dtype     what this extractor does with it
=========  ==================  ========  ==============================================
rgb        (3 cams, H, W, 3)   uint8     / 255 -> 3 channels in [0, 1]
depth      (3 cams, H, W)      uint16    mm / 1000 / 4.5 -> 1 channel in [0, 1] (0 = invalid
                                         stays 0; beyond 4.5 m clipped to 1)
joints     (6,)                float32   / pi
stage      (3,)                float32   one-hot, as is
=========  ==================  ========  ==============================================

Other keys are not read: ``route``, and ``critic_state``, the state vector that only the
asymmetric critic reads (`cfrs.agents.asymmetric` builds the actor's extractor on the space
without it).

Each camera becomes a (4, H, W) image (RGB + its own depth channel; depth only, 1 channel,
with the ``raycast`` renderer, which has no ``rgb``). One small CNN with **shared weights**
encodes the three cameras (as a batch of 3 B images); its per-camera features are
concatenated in camera order, so the layers after it still know which camera saw what.
Sharing keeps the parameter count and the replay-batch cost of three CNNs down; the cameras
look at the same scene from different poses, and the same low-level filters serve all three.
An MLP encodes joints and stage; a linear layer mixes everything into `features_dim`.

Actor and critic (and their targets) each get their own extractor (SB3's default for
DDPG/TD3/SAC, ``share_features_extractor=False``): with sharing, SB3 trains the CNN from the
actor loss only and never from the critic's TD error, which is the signal image-based
off-policy methods (SAC-AE, DrQ) rely on. The price is four CNN copies per update.

SB3 preprocessing: `preprocess_obs` divides a Box by 255 only when it is an *image space*
(uint8, 3 dimensions, bounds 0-255). Neither key here qualifies (rgb has 4 dimensions, depth is
uint16), so both arrive as raw floats; `make_agent` also passes ``normalize_images=False`` so
that this stays true if a space changes. All scaling happens here, once, in `forward`.
"""

from __future__ import annotations

import math

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

ROUTE_FEATURES: tuple[str, ...] = ("none", "vector", "phase")
"""What an rgbd learner's extractor reads of the route besides the images: nothing (this
module's `RGBDExtractor`: the paper's end-to-end agent), a distilled student's route inputs
with the vector to the active goal, or its phase only (`cfrs.agents.fine_tune`)."""
DEPTH_SCALE_MM = 1000.0
"""The env stores depth as uint16 millimetres."""
DEPTH_RANGE_M = 4.5
"""Far end of the Kinect-like range (m): depth channel = depth_m / DEPTH_RANGE_M, in [0, 1]."""


def normalise_depth(depth_mm: th.Tensor) -> th.Tensor:
    """uint16-millimetre depth (as float) -> [0, 1] with 0 (invalid) kept at 0."""
    return (depth_mm / (DEPTH_SCALE_MM * DEPTH_RANGE_M)).clamp(0.0, 1.0)


def camera_images(obs: dict[str, th.Tensor]) -> th.Tensor:
    """(B, cams, C, H, W) float images: RGB / 255 (if present) and normalised depth."""
    depth = normalise_depth(obs["depth"].float()).unsqueeze(2)  # (B, cams, 1, H, W)
    if "rgb" not in obs:
        return depth
    rgb = obs["rgb"].float().permute(0, 1, 4, 2, 3) / 255.0  # (B, cams, 3, H, W)
    return th.cat([rgb, depth], dim=2)


class RGBDExtractor(BaseFeaturesExtractor):
    """Shared-weight CNN per camera (RGB + depth channels) + MLP of joints and stage.

    Args:
        observation_space: the env's rgbd Dict space (keys depth, joints, stage; rgb optional).
        features_dim: size of the output features.
        camera_dim: features per camera after the CNN's linear projection.
        proprio_dim: features of the joints-and-stage MLP.
        channels: output channels of the three stride-2 convolutions. (16, 32, 32) costs a
            third of (32, 64, 64): on one CPU thread a batch of 64 x 3 images of 64 x 64 takes
            0.09 s instead of 0.26 s forward and backward, per network.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        features_dim: int = 256,
        camera_dim: int = 128,
        proprio_dim: int = 64,
        channels: tuple[int, int, int] = (16, 32, 32),
    ):
        super().__init__(observation_space, features_dim)
        keys = observation_space.spaces if isinstance(observation_space, gym.spaces.Dict) else {}
        if "depth" not in keys:
            raise ValueError(f"RGBDExtractor needs the rgbd Dict space, got {observation_space}")
        n_cams, height, width = observation_space["depth"].shape
        if "rgb" in keys and observation_space["rgb"].shape != (
            n_cams,
            height,
            width,
            3,
        ):
            raise ValueError(
                f"rgb shape {observation_space['rgb'].shape} does not match depth "
                f"{observation_space['depth'].shape} (expected (cams, H, W, 3))"
            )
        self.n_cams = n_cams
        self.in_channels = 4 if "rgb" in keys else 1
        self.proprio_keys = tuple(k for k in ("joints", "stage") if k in keys)
        n_proprio = sum(math.prod(observation_space[k].shape) for k in self.proprio_keys)

        # Stride-2 padded convs: 64 -> 32 -> 16 -> 8 (and 24 x 32 -> 12 x 16 -> 6 x 8 -> 3 x 4).
        c1, c2, c3 = channels
        self.cnn = nn.Sequential(
            nn.Conv2d(self.in_channels, c1, kernel_size=5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(c1, c2, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c2, c3, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        with th.no_grad():
            n_flat = self.cnn(th.zeros(1, self.in_channels, height, width)).shape[1]
        self.camera_head = nn.Sequential(nn.Linear(n_flat, camera_dim), nn.ReLU())
        self.proprio = nn.Sequential(nn.Linear(n_proprio, proprio_dim), nn.ReLU())
        self.head = nn.Sequential(
            nn.Linear(n_cams * camera_dim + proprio_dim, features_dim), nn.ReLU()
        )

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        images = camera_images(observations)  # (B, cams, C, H, W)
        b = images.shape[0]
        per_camera = self.camera_head(self.cnn(images.flatten(0, 1)))  # (B * cams, camera_dim)
        cameras = per_camera.reshape(b, -1)  # camera order kept: [cam0 | cam1 | cam2]
        parts = []
        for key in self.proprio_keys:
            x = observations[key].float().reshape(b, -1)
            parts.append(x / math.pi if key == "joints" else x)
        proprio = self.proprio(th.cat(parts, dim=1))
        return self.head(th.cat([cameras, proprio], dim=1))
