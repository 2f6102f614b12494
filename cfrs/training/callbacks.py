"""What `model.learn` does besides learning: the SB3 callbacks and the logger of a run.

Episode records (metrics.jsonl) and charts/ + reward/ scalars, checkpoints with rotation,
periodic evaluations (eval_history.jsonl, best.npz with keep_best), a progress bar, and the
TensorBoard writer that renames SB3's keys. This module imports SB3 and torch: the training
loop imports it only when it trains.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger
from torch.utils.tensorboard import SummaryWriter

from cfrs.evaluation.stats import RATE_WINDOW, summarise
from cfrs.saved_runs.envs import env_factory
from cfrs.saved_runs.folder import read_jsonl, save_checkpoint_files
from cfrs.saved_runs.models import run_episodes
from cfrs.saved_runs.train_config import VALIDATION_SEED_BASE, TrainConfig

LOG_EVERY = 1000
"""Env steps between TensorBoard dumps (besides one at every episode end)."""


def _metric_name(key: str) -> str:
    """SB3's keys -> this project's prefixes (losses/, charts/)."""
    if key.startswith("train/") and key.endswith("_loss"):
        return "losses/" + key[len("train/") :]
    return {
        "train/learning_rate": "charts/learning_rate",
        "train/ent_coef": "losses/ent_coef",
        "train/n_updates": "charts/n_updates",
        "time/fps": "charts/SPS",
    }.get(key, key)


class TensorBoardWriter(KVWriter):
    """Scalars to TensorBoard under this project's names; purges steps >= purge_step."""

    def __init__(self, run_dir: Path, purge_step: int | None) -> None:
        self.writer = SummaryWriter(log_dir=str(run_dir), purge_step=purge_step)

    def write(self, key_values, key_excluded, step=0):
        for key, value in key_values.items():
            excluded = key_excluded.get(key) or ()
            if "tensorboard" in excluded or isinstance(value, str | bool):
                continue
            if isinstance(value, int | float | np.number):
                self.writer.add_scalar(_metric_name(key), float(value), step)
        self.writer.flush()

    def close(self):
        self.writer.close()


def make_logger(run_dir: Path, purge_step: int | None) -> Logger:
    """SB3's logger of a run: TensorBoard only (`TensorBoardWriter`)."""
    return Logger(str(run_dir), [TensorBoardWriter(run_dir, purge_step)])


class EpisodeLogger(BaseCallback):
    """metrics.jsonl records and charts/ + reward/ scalars for every finished episode."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = path
        self.success: deque[bool] = deque(maxlen=RATE_WINDOW)
        self.collision: deque[bool] = deque(maxlen=RATE_WINDOW)
        self.episodes = 0
        self._last_dump = 0

    def _on_training_start(self) -> None:
        self._last_dump = self.num_timesteps
        self.episodes = self.model._episode_num
        self._file = self.path.open("a", encoding="utf-8")
        # seed the rolling windows with the episodes already on disk (resume)
        for record in read_jsonl(self.path)[-RATE_WINDOW:]:
            self.success.append(record["success"])
            self.collision.append(record["collision"])

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            stats = info.get("episode_stats")
            if stats is not None:
                self._episode(stats)
        if self.num_timesteps - self._last_dump >= LOG_EVERY:
            self._last_dump = self.num_timesteps
            self.logger.dump(self.num_timesteps)
        return True

    def _episode(self, stats: dict[str, Any]) -> None:
        self.episodes += 1
        self.success.append(stats["success"])
        self.collision.append(stats["collision"])
        record = {
            "step": int(self.num_timesteps),
            "episode": self.episodes,
            "return": stats["return"],
            "length": stats["length"],
            "success": stats["success"],
            "collision": stats["collision"],
            "truncated": stats["truncated"],
            "stage": stats["stage"],
            "failure": stats["failure"],
            "servo_steps": stats.get("servo_steps", 0),
            "scripted_start_steps": stats.get("scripted_start_steps", 0),
            "final_e_pos": stats.get("final_e_pos"),
            "final_e_rot": stats.get("final_e_rot"),
            "reward_terms": stats["reward_terms"],
            "phases": stats["phases"],
            "time": time.time(),
        }
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()
        log = self.logger
        log.record_mean("charts/episodic_return", stats["return"])
        log.record_mean("charts/episode_length", stats["length"])
        log.record("charts/success_rate", float(np.mean(self.success)))
        log.record("charts/collision_rate", float(np.mean(self.collision)))
        for key, value in stats["reward_terms"].items():
            log.record_mean(f"reward/{key}", value)
        for key, value in stats["phases"].items():
            log.record_mean(f"reward/phase_{key}", value)

    def _on_training_end(self) -> None:
        self.logger.dump(self.num_timesteps)
        self._file.close()


class Checkpointer(BaseCallback):
    """Safe checkpoints every `every` env steps, written after the step's transition is
    stored (on rollout end); keeps the newest KEEP_CHECKPOINTS."""

    def __init__(self, folder: Path, every: int, save_replay: bool, meta: dict[str, Any]):
        super().__init__()
        self.folder, self.every, self.save_replay, self.meta = folder, every, save_replay, meta
        self._due = False

    def _on_training_start(self) -> None:
        self._mark = self.num_timesteps // self.every

    def _on_step(self) -> bool:
        mark = self.num_timesteps // self.every
        if mark > self._mark:
            self._mark, self._due = mark, True
        return True

    def _on_rollout_end(self) -> None:
        if self._due:
            self._due = False
            save_checkpoint_files(self.model, self.folder, self.save_replay, self.meta)


class PeriodicEval(BaseCallback):
    """Deterministic episodes on validation seeds every `every` env steps; each record of
    eval_history.jsonl holds the wall-clock time (``time``, Unix seconds) it was written, so
    the time to a working planner is read from it (benchmarks/time_to_success.py)."""

    def __init__(
        self,
        config: TrainConfig,
        every: int,
        episodes: int,
        path: Path,
        best: tuple[Path, dict[str, Any]] | None = None,
    ):
        super().__init__()
        self.config, self.every, self.episodes, self.path = config, every, episodes, path
        self.env: gym.Env | None = None
        self.best = best
        """(best.npz, checkpoint meta) with keep_best; the best score is read back from
        the history, so a resumed run keeps comparing against it."""
        self.best_score: tuple[float, float] = (-math.inf, -math.inf)
        if best is not None and path.is_file():
            scores = [_score(r) for r in read_jsonl(path)]
            self.best_score = max(scores, default=self.best_score)

    def _on_training_start(self) -> None:
        self._mark = self.num_timesteps // self.every

    def _on_step(self) -> bool:
        mark = self.num_timesteps // self.every
        if mark > self._mark:
            self._mark = mark
            self._evaluate()
        return True

    def _evaluate(self) -> None:
        if self.env is None:
            self.env = env_factory(self.config, monitor=False)()
        seeds = range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + self.episodes)
        summary = summarise(run_episodes(self.model, self.env, seeds))
        record = {"step": int(self.num_timesteps), "time": time.time(), **summary}
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(record) + "\n")
        score = _score(summary)
        if self.best is not None and score >= self.best_score:
            from cfrs.agents.checkpoints import save_checkpoint

            self.best_score = score
            path, meta = self.best
            save_checkpoint(self.model, path, {**meta, "validation": summary})
        self.logger.record("eval/success_rate", summary["success_rate"])
        self.logger.record("eval/collision_rate", summary["collision_rate"])
        self.logger.record("eval/episodic_return", summary["mean_return"])
        self.logger.dump(self.num_timesteps)

    def _on_training_end(self) -> None:
        if self.env is not None:
            self.env.close()


class ProgressBar(BaseCallback):
    """tqdm bar over env steps (SB3's own bar needs rich, which is not a dependency)."""

    def __init__(self, total: int):
        super().__init__()
        self.total = total

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=self.total, initial=self.num_timesteps, unit="step", dynamic_ncols=True
        )
        self._shown = self.num_timesteps

    def _on_step(self) -> bool:
        self.bar.update(self.num_timesteps - self._shown)
        self._shown = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


def _score(summary: dict[str, Any]) -> tuple[float, float]:
    """Model-selection score of a periodic evaluation: success rate minus collision rate,
    ties broken by the mean validation return. Twenty layouts cannot tell 92 % from 100 %,
    so a run that holds 20 of 20 ties at every validation; the return still ranks how the
    episodes went (benchmarks/RESULTS.md, "Every seed learns"), where the latest of equal
    rates kept a model that had begun to fall."""
    rate = float(summary["success_rate"]) - float(summary["collision_rate"])
    return rate, float(summary["mean_return"])
