"""The run folder of `cfrs train`: its layout, its JSONL logs, its checkpoints, its newest model.

One run is one folder ``{out}/{env}__{exp_name}__{seed}__{YYYYmmdd-HHMMSS}`` holding

=====================  ======================================================================
config.toml            the resolved `TrainConfig` (written first; read back by ``--resume``)
events.out.tfevents.*  TensorBoard: charts/ (episodic_return, episode_length, SPS,
                       noise_scale; success_rate and collision_rate over the last 100
                       episodes), reward/ (episode mean of every reward term;
                       phase_start/avoid/align occupancy), losses/ (SB3's actor/critic
                       losses), eval/ (periodic evaluation), rollout/ (SB3's)
metrics.jsonl          one JSON record per finished training episode (env step, return,
                       success, collision, length, reward-term means, phase occupancy)
eval_history.jsonl     periodic evaluations (every `eval_every` steps, `eval_episodes`)
checkpoints/           ``step_<N>.npz`` (+ ``replay_<N>.npz``), the last two kept
model.zip              the final model (safe checkpoint format, `cfrs.saved_runs.models`)
eval.json              final evaluation on held-out seeds with 95 % Wilson intervals
learning_curve.png     success / collision rate and return against env steps
=====================  ======================================================================

Episodes: ``step`` in metrics.jsonl is SB3's ``num_timesteps`` (agent decisions);
``length`` counts env steps, which differ only with the servo finisher (one agent decision
then covers the servo's steps).

Everything that finds or names a file of a run folder is here, so the training loop,
`cfrs protocol` and the benchmarks read a run the same way.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from cfrs.atomic import atomic_write_text
from cfrs.saved_runs.train_config import TrainConfig

KEEP_CHECKPOINTS = 2
"""Checkpoints (and replay files) kept on disk."""


def new_run_dir(config: TrainConfig) -> Path:
    """A new, empty run folder for `config` (resolved: its exp_name is set); "-2", "-3", ...
    are appended where another run started in the same second."""
    env_short = config.env_id.split("/")[-1]
    if getattr(config, "cell", None) == "cluttered":  # a Textile* id trained in clutter says so
        env_short = env_short.replace("Textile", "Cluttered", 1)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = f"{env_short}__{config.exp_name}__{config.seed}__{stamp}"
    run_dir = Path(config.out) / base
    k = 1
    while True:
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return run_dir
        except FileExistsError:
            k += 1
            run_dir = Path(config.out) / f"{base}-{k}"


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Records of a .jsonl file; a torn last line (killed mid-write) is skipped."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def truncate_jsonl(path: Path, step: int, key: str = "step") -> None:
    """Keep the records of `path` logged at env steps <= `step` (or, with `key`, at
    iterations: a distill run's records count iterations)."""
    if path.exists():
        kept = [r for r in read_jsonl(path) if r.get(key, 0) <= step]
        atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in kept))


def list_checkpoints(folder: Path, prefix: str = "step") -> list[tuple[int, Path]]:
    """(step, path) of the checkpoints ``<prefix>_<N>.npz`` in `folder`, oldest first (a
    distill run numbers its checkpoints and dataset chunks by iteration: ``iter``)."""
    if not folder.is_dir():
        return []
    pattern = re.compile(rf"{re.escape(prefix)}_(\d+)\.npz")
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := pattern.fullmatch(p.name))]
    return sorted(found)


def newest_model(run_dir: Path) -> Path | None:
    """The model a run folder offers: its model.zip, else its newest checkpoint (None: neither)."""
    newest_first = [p for _, p in reversed(list_checkpoints(run_dir / "checkpoints"))]
    return next((p for p in (run_dir / "model.zip", *newest_first) if p.is_file()), None)


def save_checkpoint_files(model, folder: Path, save_replay: bool, meta: dict[str, Any]) -> Path:
    """replay_<N>.npz (optional) then step_<N>.npz, both atomic; prune to the newest two."""
    from cfrs.agents.checkpoints import save_checkpoint
    from cfrs.agents.checkpoints import save_replay as write_replay

    step = int(model.num_timesteps)
    folder.mkdir(parents=True, exist_ok=True)
    if save_replay:
        write_replay(model.replay_buffer, folder / f"replay_{step:010d}.npz", {"step": step})
    path = folder / f"step_{step:010d}.npz"
    save_checkpoint(model, path, meta)
    kept = {s for s, _ in list_checkpoints(folder)[-KEEP_CHECKPOINTS:]}
    for s, p in list_checkpoints(folder):
        if s not in kept:
            p.unlink(missing_ok=True)
    for p in folder.glob("replay_*.npz"):
        if int(p.stem.split("_")[1]) not in kept:
            p.unlink(missing_ok=True)
    return path


def warn(message: str) -> None:
    print(f"cfrs: warning: {message}", file=sys.stderr)


def read_or_set_aside(path: Path, read: Callable[[Path], Any]) -> Any:
    """`read(path)`, or None when it raises a CheckpointError: the file is then moved aside as
    ``<name>.damaged`` (kept for a look, out of the checkpoint list) with a warning."""
    from cfrs.agents.checkpoints import CheckpointError

    try:
        return read(path)
    except CheckpointError as exc:
        damaged = path.with_name(path.name + ".damaged")
        os.replace(path, damaged)
        warn(f"{exc}; moved it aside as {damaged.name}")
        return None
