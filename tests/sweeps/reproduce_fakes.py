"""Stand-ins for the training loop, the distillation and the evaluation of `cfrs reproduce`,
importable by the pool's spawned workers: they write what the real ones write that the
sweep reads (a run folder with config.toml; an evaluation's records), in milliseconds."""

import json
import os
from pathlib import Path

from cfrs.atomic import atomic_write_text
from cfrs.configuration import to_toml

FAIL_LABEL_ENV = "CFRS_FAKE_FAIL_LABEL"
"""Trials of this label raise in training (a failed trial)."""


def train(config, callbacks=()):
    """Create (or reuse, on resume) the run folder; log the call in calls.jsonl beside it."""
    folder = Path(config.out)
    with (folder / "calls.jsonl").open("a") as fh:
        fh.write(json.dumps({"resume": str(config.resume or ""), "pid": os.getpid()}) + "\n")
    if os.environ.get(FAIL_LABEL_ENV) and folder.name.startswith(os.environ[FAIL_LABEL_ENV] + "__"):
        raise RuntimeError("fake divergence: NaN in the critic")
    run = Path(config.resume) if config.resume else folder / f"Fake__{config.exp_name}__0__now"
    run.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run / "config.toml", to_toml(config))
    atomic_write_text(
        run / "metrics.jsonl",
        "".join(
            json.dumps({"step": s, "return": -s / 10, "success": s > 150, "collision": s < 50})
            + "\n"
            for s in (40, 80, 120, 160, 200)
        ),
    )
    # validations: CFRS at 90 % from step 100, UFRS from 200, URS never (the paper's ranking)
    first = {"cfrs": 100, "ufrs": 200}.get(config.reward, 10**9)
    atomic_write_text(
        run / "eval_history.jsonl",
        "".join(
            json.dumps({"step": s, "episodes": 20, "success_rate": 0.9 if s >= first else 0.1})
            + "\n"
            for s in (100, 200)
        ),
    )
    return run


def distill(config, given=()):
    """`cfrs distill` in miniature: a run folder with config.toml, one DAgger iteration's
    metrics and a validation; a resume reuses it. Logs the call (and the teacher given)."""
    run = Path(config.resume) if config.resume else None
    folder = run.parent if run else Path(config.out)
    with (folder / "calls.jsonl").open("a") as fh:
        record = {"resume": str(config.resume or ""), "teacher": config.teacher, "pid": os.getpid()}
        fh.write(json.dumps(record) + "\n")
    if run is None:
        run = folder / f"Fake__{config.exp_name}__{config.seed}__now"
        run.mkdir(parents=True)
        atomic_write_text(run / "config.toml", to_toml(config))
    metrics = {"iteration": 1, "env_steps": 40, "collect_s": 1.5, "fit_s": 2.5}
    atomic_write_text(run / "metrics.jsonl", json.dumps(metrics) + "\n")
    validation = {"iteration": 1, "episodes": 10, "successes": 9, "success_rate": 0.9}
    atomic_write_text(run / "eval_history.jsonl", json.dumps(validation) + "\n")
    return run


def evaluate(trial, policy):
    """Episode k succeeds when (seed + k) % 3 == 0 and collides when it is 1 (a built-in
    policy's seed counting as 0): the numbers depend on the trial only, as a deterministic
    evaluation's do. The result names the `policy` evaluated (a run folder, a built-in's
    name, a chain of run folders), as `cfrs eval`'s does."""
    records = []
    for k in range(trial.eval_episodes):
        v = ((trial.seed or 0) + k + len(trial.arm)) % 3
        records.append(
            {
                "seed": 10_000_000 + k,
                "n_obstacles": 3 + k % 5,
                "success": v == 0,
                "collision": v == 1,
                "steps": 10 + k,
                "wall_s": 0.01,
            }
        )
    n = len(records)
    s = sum(r["success"] for r in records)
    c = sum(r["collision"] for r in records)
    return {
        "policy": str(policy),
        "episodes": n,
        "successes": s,
        "success_rate": s / n,
        "collisions": c,
        "collision_rate": c / n,
        "records": records,
    }
