"""RL fine-tuning of a distilled student: the student's networks inside an SB3 TD3 / DDPG.

A distilled student (`cfrs.agents.student.Student`) is an RGB-D extractor, the route's
inputs and an MLP head with a tanh output. SB3's TD3 actor is a features extractor and an
MLP with a tanh output, so the student fits it exactly when the extractor also reads the
route: `RouteRGBDExtractor` (``route_features = "vector"`` or ``"phase"``) is the student's
extractor and route inputs as one SB3 features extractor. `copy_student` then puts the
student's weights into the actor and its target, and the student's image encoder into each
critic's extractor (their Q heads start fresh), so the critics start from features that
already see the obstacles.

Two things keep the learner from undoing the student before its critic knows anything
(`fine_tune_class`):

- ``critic_warmup_steps``: the first N gradient steps train only the critics. The actor's
  learning rate is held at 0 (its target moves by Polyak averaging towards an actor that
  does not change, so it stays the student), and Adam's moments of those steps are dropped
  when the actor starts to learn.
- ``warmup_actions = "policy"``: the steps before ``learning_starts`` are the policy's own
  actions with its exploration noise, not uniform random ones, so the first replay data are
  the student's behaviour and its neighbourhood rather than the random flailing a critic
  trained from scratch would need.

A warm-up alone was not enough (benchmarks/RESULTS.md, issue 29, session 28): a critic that
has seen only the student's successes rates actions it never saw, and the actor's first
updates followed it into the stacks. ``student_bc_weight`` keeps the actor near the student
after the warm-up (`StudentAnchor`): its loss is TD3+BC's (Fujimoto & Gu 2021), with the
frozen student's action on each replay state as the cloned action,

    L_actor = -mean Q1(s, pi(s)) / mean|Q1(s, pi(s))| + w * mean ||pi(s) - student(s)||^2,

so the Q term can move the policy only as far as it pays against the distance to the
student; ``student_bc_decay_steps`` lets w fall to 0 once the critic has data of its own.
"""

from __future__ import annotations

import copy
import functools
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from cfrs.agents.demonstrations import DemonstrationLearner, linear_decay
from cfrs.agents.extractors import ROUTE_FEATURES, RGBDExtractor
from cfrs.agents.student import PHASE_INPUTS, ROUTE_INPUTS, route_inputs

IMAGE_KEYS = ("rgb", "depth", "joints", "stage")


class RouteRGBDExtractor(BaseFeaturesExtractor):
    """`RGBDExtractor` on the images, joints and stage, then the route's inputs beside its
    features (`cfrs.agents.student.route_inputs`, or the phase part alone): the features a
    student's head reads, for an SB3 policy."""

    def __init__(
        self, observation_space: gym.spaces.Dict, features_dim: int = 256, route_vector: bool = True
    ):
        keys = getattr(observation_space, "spaces", {})
        if "route" not in keys:
            raise ValueError(
                f"route_features: the observation has no route to read, got {observation_space}"
            )
        width = ROUTE_INPUTS if route_vector else PHASE_INPUTS
        super().__init__(observation_space, features_dim + width)
        images = gym.spaces.Dict({k: observation_space[k] for k in IMAGE_KEYS if k in keys})
        self.images = RGBDExtractor(images, features_dim=features_dim)
        self.route_vector = bool(route_vector)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        route = observations["route"].float()
        inputs = route_inputs(route) if self.route_vector else route[:, :PHASE_INPUTS]
        return th.cat([self.images(observations), inputs], dim=1)


def route_policy_kwargs(route_features: str, features_dim: int) -> dict[str, Any]:
    """SB3 policy kwargs of an rgbd learner whose extractor reads the route."""
    if route_features not in ROUTE_FEATURES[1:]:
        raise ValueError(f"route_features: {route_features!r} reads no route")
    return {
        "features_extractor_class": RouteRGBDExtractor,
        "features_extractor_kwargs": {
            "features_dim": features_dim,
            "route_vector": route_features == "vector",
        },
    }


def student_route_features(student) -> str:
    """The `route_features` a student's head reads (none, vector or phase)."""
    if not student.uses_route:
        return "none"
    return "vector" if student.route_vector else "phase"


def _linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def _image_encoder(extractor: nn.Module) -> nn.Module:
    """The RGBDExtractor inside an SB3 policy's extractor (itself, or a RouteRGBDExtractor's)."""
    return extractor.images if isinstance(extractor, RouteRGBDExtractor) else extractor


def copy_student(model, student) -> list[str]:
    """Put `student`'s weights into the TD3 / DDPG `model`: the extractor and head into the
    actor and its target, the image encoder into every critic extractor that is an RGB-D one
    (an asymmetric critic reads the state and keeps its own). Returns the networks copied
    into; a ValueError names the first layer whose shape differs."""
    wanted = student_route_features(student)
    got = getattr(model.actor.features_extractor, "route_vector", None)
    have = "none" if got is None else ("vector" if got else "phase")
    if have != wanted:
        raise ValueError(
            f"route_features: the student reads route {wanted!r}, the learner {have!r}"
        )
    encoder = student.extractor.state_dict()
    copied = []
    for name in ("actor", "actor_target"):
        actor = getattr(model, name)
        _load(_image_encoder(actor.features_extractor), encoder, f"{name} extractor")
        mine, theirs = _linears(actor.mu), _linears(student.head)
        if [m.weight.shape for m in mine] != [t.weight.shape for t in theirs]:
            raise ValueError(
                f"net_arch: the student's head has layers "
                f"{[tuple(t.weight.shape) for t in theirs]}, the {name}'s "
                f"{[tuple(m.weight.shape) for m in mine]}"
            )
        with th.no_grad():
            for m, t in zip(mine, theirs, strict=True):
                m.weight.copy_(t.weight)
                m.bias.copy_(t.bias)
        copied.append(name)
    for name in ("critic", "critic_target"):
        extractor = getattr(model, name).features_extractor
        if isinstance(_image_encoder(extractor), RGBDExtractor):
            _load(_image_encoder(extractor), encoder, f"{name} extractor")
            copied.append(f"{name} extractor")
    return copied


def _load(module: nn.Module, state: dict[str, th.Tensor], what: str) -> None:
    mine = module.state_dict()
    for key, value in state.items():
        if key not in mine or mine[key].shape != value.shape:
            shape = None if key not in mine else tuple(mine[key].shape)
            raise ValueError(
                f"{what}: the student's {key} is {tuple(value.shape)}, the learner's {shape} "
                "(image_size and features_dim must be the student's)"
            )
    module.load_state_dict(state)


class StudentAnchor(DemonstrationLearner):
    """Mixin over SB3's TD3 / DDPG: the cloning term of `DemonstrationLearner`, cloning the
    frozen student's actions on the replay batch's own states (module docstring).

    Without a student (``student_actor is None``: a model built for evaluation) the update is
    TD3's own."""

    student_actor: nn.Module | None = None
    student_bc_weight: float = 0.0
    student_bc_decay_steps: int = 0

    def clones(self) -> bool:
        return self.student_actor is not None

    def cloning_weight(self) -> float:
        return linear_decay(self.student_bc_weight, self.student_bc_decay_steps, self.num_timesteps)

    def _cloning_loss(self, batch, pi: th.Tensor) -> tuple[th.Tensor, None]:
        with th.no_grad():
            target = self.student_actor(batch.observations)
        return ((pi - target) ** 2).sum(dim=1).mean(), None


def anchor_to_student(model) -> None:
    """Freeze a copy of `model`'s actor, just loaded with the student (`copy_student`), as
    the actions its cloning term pulls towards."""
    anchor = copy.deepcopy(model.actor)
    anchor.optimizer = None
    anchor.requires_grad_(False)
    anchor.set_training_mode(False)
    model.student_actor = anchor


@functools.cache
def fine_tune_class(
    base: type, critic_warmup_steps: int, policy_warmup: bool, anchored: bool = False
) -> type:
    """`base` (SB3 TD3 or DDPG) with the critic warm-up, the policy's own warm-up actions and,
    when `anchored`, the cloning term towards the student (module docstring); one class per
    setting."""
    if anchored:
        base = type(f"{base.__name__}Anchored", (StudentAnchor, base), {})

    class FineTune(base):
        def _update_learning_rate(self, optimizers) -> None:
            super()._update_learning_rate(optimizers)
            frozen = self._n_updates < critic_warmup_steps
            if frozen:
                for group in self.actor.optimizer.param_groups:
                    group["lr"] = 0.0
            elif getattr(self, "_actor_was_frozen", False):
                self.actor.optimizer.state.clear()  # moments of the frozen steps
            self._actor_was_frozen = frozen

        def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
            starts = 0 if policy_warmup else learning_starts
            return super()._sample_action(starts, action_noise, n_envs)

    FineTune.__name__ = FineTune.__qualname__ = f"{base.__name__}FineTune"
    return FineTune
