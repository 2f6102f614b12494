"""Asymmetric actor-critic for the rgbd agent: the actor on the images, the critic on the state.

Why. The critic is used only in training, so it may read what the deployed policy will not
have (Pinto et al. 2018, "Asymmetric Actor Critic for Image-Based Robot Learning"): the
env's 63-number state vector, the state agent's own input. A Q function of the state is
learned from the reward much as the state agent's is, without first learning to see; the
actor, which is what `cfrs eval` runs, gets its gradient dQ/da from that critic and still
reads only the cameras, the joints and the stage. It is privileged information in training,
so a learning aid (`cfrs.saved_runs.train_config.learning_aids`: "asymcritic").

Where the state comes from. The env puts it into the rgbd Dict under ``critic_state``
(``TextileCellEnv(critic_state=True)``), so it is stored in the replay buffer beside the
images and a sampled batch holds both: SB3's update loop is unchanged.

How, in SB3 2.x. ``policy_kwargs`` name one ``features_extractor_class`` for actor and critic
alike; TD3's and SAC's policies build every network through ``make_actor`` and
``make_critic``, so `StateCriticMixin` overrides those two. The critic (and its target) get
`StateVectorExtractor`, which returns ``critic_state`` as it is: their MLPs then read
(state, action) exactly as the state agent's critic does. The actor (and its target) get the
configured image extractor built on the Dict space *without* ``critic_state``, so whatever
that extractor is, no layer of it is sized for or reads the state. The two never share an
extractor (``share_features_extractor=False``, SB3's default for these policies).
"""

from __future__ import annotations

import math

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import MultiInputPolicy as SACMultiInputPolicy
from stable_baselines3.td3.policies import MultiInputPolicy as TD3MultiInputPolicy

from cfrs.envs.cell_env import CRITIC_STATE_KEY


def actor_space(observation_space: spaces.Dict) -> spaces.Dict:
    """The Dict space the actor reads: the observation's without ``critic_state``."""
    return spaces.Dict({k: v for k, v in observation_space.spaces.items() if k != CRITIC_STATE_KEY})


def check_critic_space(observation_space: spaces.Space) -> None:
    """ValueError (naming asymmetric) unless the observation is a Dict with ``critic_state``."""
    if not (
        isinstance(observation_space, spaces.Dict) and CRITIC_STATE_KEY in observation_space.spaces
    ):
        raise ValueError(
            f"asymmetric: the critic reads {CRITIC_STATE_KEY!r} of the rgbd Dict observation "
            f"(an env made with critic_state=True), got {observation_space}"
        )


class StateVectorExtractor(BaseFeaturesExtractor):
    """The critic's features: the observation's ``critic_state``, flattened, unscaled (the
    state agent's critic reads the same numbers)."""

    def __init__(self, observation_space: spaces.Dict):
        check_critic_space(observation_space)
        super().__init__(observation_space, math.prod(observation_space[CRITIC_STATE_KEY].shape))

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return observations[CRITIC_STATE_KEY].float().flatten(1)


class StateCriticMixin:
    """Critic on `StateVectorExtractor`, actor on the configured extractor without the state
    (mixed into SB3's TD3 and SAC ``MultiInputPolicy``)."""

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None):
        if features_extractor is None:
            features_extractor = self.features_extractor_class(
                actor_space(self.observation_space), **self.features_extractor_kwargs
            )
        return super().make_actor(features_extractor)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None):
        if features_extractor is not None:
            raise ValueError(
                "asymmetric: the critic reads the state, not the actor's image features "
                "(share_features_extractor must stay False)"
            )
        return super().make_critic(StateVectorExtractor(self.observation_space))


class AsymmetricTD3Policy(StateCriticMixin, TD3MultiInputPolicy):
    """TD3's (and DDPG's) Dict policy with the state critic."""


class AsymmetricSACPolicy(StateCriticMixin, SACMultiInputPolicy):
    """SAC's Dict policy with the state critic."""


POLICIES: dict[str, type] = {
    "ddpg": AsymmetricTD3Policy,
    "td3": AsymmetricTD3Policy,
    "sac": AsymmetricSACPolicy,
}
"""Algorithm name -> its asymmetric SB3 policy (DDPG uses TD3's policy, as in SB3)."""
