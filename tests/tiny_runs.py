"""A `cfrs train` run small enough for a test (60 TD3 steps, seconds): a real run folder to
load, export, evaluate or chain, not a planner."""

from pathlib import Path


def tiny_trained_run(
    out: Path, env_id: str = "cfrs/TextileReach-v0", action_mode: str = "tcp_task", **changes
) -> Path:
    """Train the tiny run into `out` and return its folder (``changes``: TrainConfig fields
    to set or override)."""
    from cfrs.saved_runs.train_config import TrainConfig
    from cfrs.training.train import train

    tiny = dict(
        env_id=env_id,
        algorithm="td3",
        action_mode=action_mode,
        phase_goals=True,
        total_steps=60,
        learning_starts=30,
        batch_size=16,
        net_arch=(16, 16),
        max_episode_steps=20,
        checkpoint_every=0,
        eval_every=0,
        final_eval_episodes=0,
        out=out,
        progress_bar=False,
    )
    return train(TrainConfig(**{**tiny, **changes}))
