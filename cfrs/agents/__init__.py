"""`cfrs.agents`: builds the learners (DDPG, TD3, SAC), their exploration and checkpoints,
and the demonstration-aided variant of DDPG and TD3 (`cfrs.agents.demonstrations`).

State-based and image-based agents differ only in the feature extractor (`RGBDExtractor`).
"""

from cfrs.agents.builders import (
    ALGORITHMS,
    LIBRARIES,
    AgentConfig,
    exploration_callback,
    make_agent,
    replay_capacity,
    resolve_buffer_size,
    transition_bytes,
)
from cfrs.agents.checkpoints import (
    CheckpointError,
    library_of,
    load_replay,
    read_checkpoint,
    restore_checkpoint,
    save_checkpoint,
    save_replay,
)
from cfrs.agents.demonstrations import (
    DemonstrationCallback,
    DemonstrationError,
    record_demonstrations,
    with_demonstrations,
)
from cfrs.agents.extractors import RGBDExtractor
from cfrs.agents.finisher import ServoFinisher
from cfrs.agents.noise import EpsilonDecay, NoiseScheduleCallback, ScaledNoise, ou_noise

__all__ = [
    "ALGORITHMS",
    "LIBRARIES",
    "AgentConfig",
    "CheckpointError",
    "DemonstrationCallback",
    "DemonstrationError",
    "EpsilonDecay",
    "NoiseScheduleCallback",
    "RGBDExtractor",
    "ScaledNoise",
    "ServoFinisher",
    "exploration_callback",
    "library_of",
    "load_replay",
    "make_agent",
    "ou_noise",
    "read_checkpoint",
    "record_demonstrations",
    "replay_capacity",
    "resolve_buffer_size",
    "restore_checkpoint",
    "save_checkpoint",
    "save_replay",
    "transition_bytes",
    "with_demonstrations",
]
