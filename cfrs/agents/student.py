"""The distilled student: `RGBDExtractor` on the cameras and joints, plus an MLP actor.

It reads only what an arm with cameras knows of itself (`STUDENT_KEYS`):

=========  ========  ==============================================================
key        shape     what the student does with it
=========  ========  ==============================================================
rgb        (3, H, W, 3)  the extractor's CNN (absent with the raycast renderer)
depth      (3, H, W)     the extractor's CNN
joints     (6,)          the extractor's proprioception MLP
stage      (3,)          the extractor's proprioception MLP
route      (7,)          `route_inputs`: the policy's own latched phase (one-hot), the
                         fraction of its goals passed, and the vector to its active phase
                         goal as three scalings (/ 10 cm, over its length + 5 cm, over its
                         length + 1 cm, as the state's leg_delta / leg_dir / leg_fine)
=========  ========  ==============================================================

Nothing of the privileged state (obstacle distances, the goal pose, velocities) is read: the
forward pass looks up these keys and no others. The head maps ``[features, route inputs]``
through ``net_arch`` ReLU layers to six tanh outputs, the env's normalised action.
`predict` has SB3's signature, so `cfrs.saved_runs.models.run_episodes` and
`cfrs.policies.trained.TrainedPolicy` drive a student as they drive a trained model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from torch import nn

from cfrs.agents.extractors import RGBDExtractor

STUDENT_KEYS: tuple[str, ...] = ("rgb", "depth", "joints", "stage", "route")
"""The observation keys a student may read: images, joint angles, stage, own route."""
ROUTE_INPUTS = 13
"""Width of `route_inputs`: phase one-hot 3, goals passed 1, three scalings of the vector 9."""
PHASE_INPUTS = 4
"""Width of the route's phase part alone: phase one-hot 3, fraction of goals passed 1."""
LOCALIZED_ESTIMATE = 4
"""Outputs of the obstacle head the action may read (`Student(obstacle_to_action=True)`):
d_min and nearest_dir, the first four obstacle targets."""
ROUTE_SCALE_M = 0.1
"""The route vector's first scaling: metres / 10 cm."""


def route_inputs(route: th.Tensor) -> th.Tensor:
    """(B, 7) route observations -> (B, 13) inputs: phase one-hot and fraction passed as
    they are, and the vector to the active goal / 10 cm, / (its length + 5 cm) and
    / (its length + 1 cm) (direction far away, resolved in the last centimetre)."""
    delta = route[:, 4:7]
    length = th.linalg.vector_norm(delta, dim=1, keepdim=True)
    return th.cat(
        [route[:, :4], delta / ROUTE_SCALE_M, delta / (length + 0.05), delta / (length + 0.01)],
        dim=1,
    )


class Student(nn.Module):
    """RGB-D extractor + MLP head with tanh output, on the student's observation keys.

    Args:
        observation_space: the env's rgbd Dict space (keys beyond `STUDENT_KEYS` are left out).
        action_dim: size of the action (6).
        features_dim: output size of the RGB-D extractor.
        net_arch: hidden layer sizes of the head.
        route_vector: whether the head reads the route's vector to the active phase goal.
            Without it the student knows only which phase it is in and how much of its route
            is done, and must find where the goal is in its images: the route's goals come
            from the cell's true geometry, and with their vector a student can follow the
            route without looking (benchmarks/student_input_probe.py).
        obstacle_dim: width of a second head on the extractor's features alone that predicts
            the obstacles near the TCP (`cfrs.distillation.distill.obstacle_targets`) in
            training; 0: none. It never drives the action: it makes the image encoder find
            the stacks, which the action loss alone may leave to the route and joints.
        obstacle_to_action: whether the action head also reads that head's estimate of
            d_min and nearest_dir (its first `LOCALIZED_ESTIMATE` outputs, detached), as the
            teacher reads them in its state; needs ``obstacle_dim``.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        action_dim: int = 6,
        features_dim: int = 256,
        net_arch: Sequence[int] = (256, 256),
        route_vector: bool = True,
        obstacle_dim: int = 0,
        obstacle_to_action: bool = False,
    ):
        super().__init__()
        if obstacle_to_action and obstacle_dim < LOCALIZED_ESTIMATE:
            raise ValueError(
                f"obstacle_to_action reads {LOCALIZED_ESTIMATE} outputs of the obstacle "
                f"head, but obstacle_dim is {obstacle_dim}"
            )
        if (
            not isinstance(observation_space, gym.spaces.Dict)
            or "depth" not in observation_space.spaces
        ):
            raise ValueError(f"Student needs the rgbd Dict space, got {observation_space}")
        self.keys = tuple(k for k in STUDENT_KEYS if k in observation_space.spaces)
        """The observation keys it reads (a subset of `STUDENT_KEYS`)."""
        image_space = gym.spaces.Dict(
            {k: observation_space[k] for k in self.keys if k in ("rgb", "depth", "joints", "stage")}
        )
        self.extractor = RGBDExtractor(image_space, features_dim=features_dim)
        self.uses_route = "route" in self.keys
        self.route_vector = bool(route_vector)
        route_width = ROUTE_INPUTS if self.route_vector else PHASE_INPUTS
        self.obstacle_to_action = bool(obstacle_to_action)
        layers: list[nn.Module] = []
        width = features_dim + (route_width if self.uses_route else 0)
        width += LOCALIZED_ESTIMATE if self.obstacle_to_action else 0
        for size in net_arch:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        layers += [nn.Linear(width, action_dim), nn.Tanh()]
        self.head = nn.Sequential(*layers)
        self.obstacle_head = (
            nn.Sequential(nn.Linear(features_dim, 128), nn.ReLU(), nn.Linear(128, obstacle_dim))
            if obstacle_dim > 0
            else None
        )

    @property
    def device(self) -> th.device:
        return next(self.parameters()).device

    def forward(self, obs: Mapping[str, th.Tensor]) -> th.Tensor:
        return self.act_and_predict(obs)[0]

    def act_and_predict(self, obs: Mapping[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor | None]:
        """(actions, predicted obstacles or None without the obstacle head), one encoder pass."""
        features = self.extractor({k: obs[k] for k in self.keys if k != "route"})
        predicted = self.obstacle_head(features) if self.obstacle_head is not None else None
        parts = [features]
        if self.obstacle_to_action:
            parts.append(predicted[:, :LOCALIZED_ESTIMATE].detach())
        if self.uses_route:
            route = obs["route"].float()
            parts.append(route_inputs(route) if self.route_vector else route[:, :PHASE_INPUTS])
        return self.head(th.cat(parts, dim=1)), predicted

    def tensors(self, obs: Mapping[str, np.ndarray], batched: bool = True) -> dict[str, th.Tensor]:
        """The arrays of the student's keys as tensors on its device (depth as float32:
        torch has little uint16 arithmetic); a single observation gets a batch axis."""
        out = {}
        for key in self.keys:
            value = np.asarray(obs[key])
            if value.dtype == np.uint16:
                value = value.astype(np.float32)
            tensor = th.as_tensor(value, device=self.device)
            out[key] = tensor if batched else tensor.unsqueeze(0)
        return out

    def predict(self, obs: Mapping[str, Any], deterministic: bool = True):
        """(action, None) for one observation, as SB3's ``predict`` (always deterministic)."""
        with th.no_grad():
            action = self(self.tensors(obs, batched=False))[0]
        return action.cpu().numpy().astype(np.float32), None
