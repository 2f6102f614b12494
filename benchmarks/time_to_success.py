"""Time to a working planner: wall-clock and env steps to 90 % validation success, side by side.

    MUJOCO_GL=egl .venv/bin/python benchmarks/time_to_success.py --config configs/cfrs_full.toml \
        --variant 'recipe:' --variant 'tf8gs4: train_freq = 8, gradient_steps = 4' \
        --seeds 0,1,2 --parallel 2 --eval-episodes 200 --json benchmarks/time_to_success_full.json

A variant is ``NAME: CHANGES``, CHANGES the body of a TOML inline table of `TrainConfig`
fields (``net_arch = [128, 128], algorithm = "sac"``); its key ``env`` is a table of
environment variables for the process instead (``env = {XLA_FLAGS = "..."}``). The first
variant is the baseline the others are compared with.

Every (variant, seed) is one `cfrs train` process of the recipe with the changes (and
``keep_best``, no final evaluation: the held-out one below replaces it). The processes run
``--parallel`` at a time, seed by seed with the variants in turn, so the variants of a seed
train beside each other under the same load. While they run, each run's eval_history.jsonl
(validation on seeds 20,000,000 + k, timed) is read: the first record at or above
``--target`` gives the env steps and the wall-clock from the launch of the process (its
imports, JIT compilation and validations included: what a user waits). With
``--stop-at-target`` the run is stopped there; else it trains its recipe's budget. The kept
model (model.zip, or best.npz of a stopped run: keep_best's choice so far) is then evaluated
by `cfrs eval` on ``--eval-episodes`` held-out layouts (seeds 10,000,000 + k, 3-7 obstacles).
Run again with the same arguments, the benchmark goes on where it stopped: finished runs
and evaluations are kept, an unfinished run resumes from its last checkpoint (its
wall-clock then includes the time it was down, and its row says ``resumed``). On a machine
without the run folders (a fresh one), ``--carry EARLIER.json`` keeps the rows of a result
this benchmark wrote before (repeat it for several) for the jobs it measured (same variant,
seed and config; rows say ``carried`` and the machine they were measured on) and runs the
rest.

The JSON names the machine and its load (the 1-minute load average while the runs trained,
and the other `cfrs` processes found at the start); the table prints per run and per variant
(median over seeds) env steps/s, gradient updates/s, steps and wall-clock to the target, and
held-out success and collisions with 95 % Wilson intervals.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError, from_dict, load_toml, to_toml
from cfrs.evaluation.stats import bootstrap_interval, iqm, wilson_interval
from cfrs.saved_runs.folder import read_jsonl
from cfrs.saved_runs.train_config import TrainConfig

POLL_S = 5.0
"""Seconds between two reads of the running runs' validation histories."""


@dataclass(frozen=True)
class Variant:
    name: str
    changes: dict[str, Any]
    env: dict[str, str]


@dataclass
class Job:
    variant: Variant
    seed: int
    config: TrainConfig
    config_path: Path
    """OUT/NAME__SEED.toml; beside it .log, .launch.json (the first launch's time) and
    .eval.json (the held-out evaluation)."""
    process: subprocess.Popen | None = None
    launched: float = 0.0
    """Unix time of the first launch (kept across relaunches of the benchmark)."""
    ended: float = 0.0
    resumed: bool = False
    """Trained in more than one process (the benchmark was relaunched): its wall-clock to
    the target, if reached after the first, includes the time it was down."""
    reached: dict[str, Any] | None = None
    """The first validation record at or above the target, with ``wall_s`` added."""
    last: dict[str, Any] | None = None
    stopped: bool = False
    loads: list[float] = field(default_factory=list)

    def beside(self, suffix: str) -> Path:
        return self.config_path.with_suffix(suffix)


def parse_variant(text: str) -> Variant:
    """``NAME: CHANGES`` (see the module docstring) as a Variant; a bad one is named."""
    name, sep, body = text.partition(":")
    name = name.strip()
    if not sep or not name or not name.replace("_", "").replace("-", "").isalnum():
        raise SystemExit(f"--variant {text!r}: want NAME: CHANGES (NAME of letters, digits, _ -)")
    try:
        changes = tomllib.loads(f"v = {{{body}}}")["v"]
    except tomllib.TOMLDecodeError as error:
        raise SystemExit(f"--variant {name}: {body!r} is not a TOML table body ({error})") from None
    env = changes.pop("env", {})
    if not isinstance(env, dict) or not all(isinstance(v, str) for v in env.values()):
        raise SystemExit(f"--variant {name}: env must be a table of strings, got {env!r}")
    return Variant(name, changes, env)


def job_config(recipe: Path, variant: Variant, seed: int, out: Path) -> TrainConfig:
    """The recipe with the variant's changes, trained into OUT/NAME, kept by validation."""
    values = {
        **load_toml(TrainConfig, recipe),
        **variant.changes,
        "seed": seed,
        "out": str(out / variant.name),
        "keep_best": True,
        "final_eval_episodes": 0,
        "final_video": False,
        "progress_bar": False,
        "explain": False,
    }
    try:
        config = from_dict(TrainConfig, values, source=f"{recipe} + variant {variant.name}")
    except ConfigError as error:
        raise SystemExit(str(error)) from None
    if config.eval_every <= 0:
        raise SystemExit(f"{recipe}: eval_every is 0; the time to success needs validations")
    return config


def run_folder(job: Job) -> Path | None:
    """The job's run folder (the newest of its seed under OUT/NAME), once it exists."""
    found = [
        p for p in Path(job.config.out).glob(f"*__{job.seed}__*") if (p / "config.toml").is_file()
    ]
    found.sort(key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


def watch(job: Job, target: float) -> None:
    """Read the job's validation history: the latest record, and the first at the target."""
    folder = run_folder(job)
    history = folder / "eval_history.jsonl" if folder else None
    if history is None or not history.is_file():
        return
    records = read_jsonl(history)
    if records:
        job.last = records[-1]
    if job.reached is None:
        for record in records:
            if record["success_rate"] >= target:
                wall = record["time"] - job.launched if "time" in record else None
                job.reached = {**record, "wall_s": wall}
                break


def launch(job: Job, target: float, stop: bool) -> bool:
    """Start (or resume) the job's `cfrs train`; False when there is nothing left to train:
    its run is finished, or it reached the target and runs stop there. A relaunched
    benchmark finds its jobs' folders and goes on from their last checkpoints."""
    job.config_path.parent.mkdir(parents=True, exist_ok=True)
    if job.config_path.is_file():  # by value: a newer cfrs documents its fields otherwise
        earlier = from_dict(TrainConfig, load_toml(TrainConfig, job.config_path))
        if earlier != job.config:
            raise SystemExit(
                f"{job.config_path}: holds another config for variant {job.variant.name}; "
                "give the changed variant a new NAME or another --out"
            )
    else:
        atomic_write_text(job.config_path, to_toml(job.config))
    stamp = job.beside(".launch.json")
    first = json.loads(stamp.read_text()) if stamp.is_file() else {"launched": time.time()}
    job.launched, job.resumed = first["launched"], first.get("resumed", False)
    job.loads, job.ended = list(first.get("loads", [])), first.get("ended", 0.0)
    folder = run_folder(job)
    if folder is not None and not stamp.is_file():
        raise SystemExit(
            f"{folder}: a run of seed {job.seed} this benchmark did not launch; "
            "remove it or give another --out"
        )
    watch(job, target)
    if folder is not None and ((folder / "model.zip").is_file() or (stop and job.reached)):
        job.stopped = job.reached is not None and not (folder / "model.zip").is_file()
        return False
    command = [sys.executable, "-m", "cfrs.cli", "train", "--progress-bar", "false"]
    if folder is None:
        command += ["--config", str(job.config_path)]
    else:
        command += ["--resume", str(folder)]
        job.resumed = True
    remember(job)
    log = job.beside(".log").open("a")
    job.process = subprocess.Popen(
        command, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, **job.variant.env}
    )
    return True


def remember(job: Job) -> None:
    """Keep the job's launch time, load samples and end in OUT/NAME__SEED.launch.json, so a
    relaunched benchmark reports a finished run as the run that measured it did."""
    record = {"launched": job.launched, "resumed": job.resumed, "ended": job.ended}
    atomic_write_text(job.beside(".launch.json"), json.dumps({**record, "loads": job.loads}))


def stop_process(process: subprocess.Popen) -> None:
    """SIGTERM (a process started in the background ignores SIGINT), then SIGKILL if it
    has not gone in a minute. The run keeps its checkpoints and best.npz."""
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def train_all(jobs: list[Job], parallel: int, target: float, stop: bool) -> None:
    queue, running = list(jobs), []
    while queue or running:
        while queue and len(running) < parallel:
            job = queue.pop(0)
            if launch(job, target, stop):
                running.append(job)
        time.sleep(POLL_S)
        load = os.getloadavg()[0]
        for job in list(running):
            job.loads.append(load)
            watch(job, target)
            if stop and job.reached is not None and job.process.poll() is None:
                stop_process(job.process)
                job.stopped = True
            if job.process.poll() is not None:
                job.ended = time.time()
                watch(job, target)
                running.remove(job)
                remember(job)
                if job.process.returncode != 0 and not job.stopped:
                    print(
                        f"{job.variant.name} seed {job.seed}: cfrs train exited "
                        f"{job.process.returncode}; see {job.config_path.with_suffix('.log')}"
                    )


def kept_model(folder: Path) -> Path:
    """model.zip of a finished run, else best.npz (keep_best's choice at the stop)."""
    for name in ("model.zip", "best.npz"):
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"{folder}: neither model.zip nor best.npz")


def evaluate_all(
    jobs: list[Job], episodes: int, parallel: int, on_result=None
) -> dict[int, dict[str, Any]]:
    """`cfrs eval` of every job's kept model on the same held-out layouts, `parallel` at once;
    ``on_result(results)`` after each one that finishes (a partial result is written)."""
    pending = [(k, j) for k, j in enumerate(jobs) if run_folder(j) is not None]
    running: list[tuple[int, subprocess.Popen, Path]] = []
    results: dict[int, dict[str, Any]] = {}
    while pending or running:
        while pending and len(running) < parallel:
            k, job = pending.pop(0)
            out = job.beside(".eval.json")
            model = kept_model(run_folder(job))
            if out.is_file() and out.stat().st_mtime > model.stat().st_mtime:
                earlier = json.loads(out.read_text())  # evaluated before a relaunch
                if earlier.get("episodes") == episodes:
                    results[k] = earlier
                    continue
            command = [
                sys.executable,
                "-m",
                "cfrs.cli",
                "eval",
                "--policy",
                str(model),
                "--episodes",
                str(episodes),
                "--json",
                str(out),
            ]
            running.append((k, subprocess.Popen(command, stdout=subprocess.DEVNULL), out))
        time.sleep(POLL_S)
        for item in list(running):
            k, process, out = item
            if process.poll() is not None:
                running.remove(item)
                if out.is_file():
                    results[k] = json.loads(out.read_text())
                    if on_result is not None:
                        on_result(results)
    return results


def updates_per_step(config: TrainConfig) -> float:
    """Gradient steps per env step of the config (Algorithm 1's is one)."""
    if config.gradient_steps == -1:
        return 1.0
    return config.gradient_steps / (config.train_freq * config.n_envs)


def config_digest(config: TrainConfig) -> str:
    """16 hex digits over every field of the job's config but ``out``, leaving out a field
    added later while it has the value that trains as before it existed (as trial ids do,
    `cfrs.sweeps.trials.NEUTRAL_ADDITIONS`): a row measured from this config on another
    machine, into another --out or by an older cfrs may be carried (`carry`)."""
    from cfrs.sweeps.trials import NEUTRAL_ADDITIONS, identity_fields

    values = identity_fields(dataclasses.asdict(config), ("out",), NEUTRAL_ADDITIONS)
    text = json.dumps(values, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def carry(
    jobs: list[Job], priors: list[dict[str, Any]], target: float, stop: bool, episodes: int
) -> dict[int, dict[str, Any]]:
    """Rows of earlier results (JSONs this benchmark wrote, maybe on other machines) for the
    jobs they already measured: same variant, seed and config digest, same target, stop and
    held-out episodes. Those jobs are neither trained nor evaluated again, so a sweep can be
    spread over machines whose run folders do not survive; each carried row says so and
    names the machine it was measured on."""
    done: dict[tuple, dict[str, Any]] = {}
    for prior in priors:
        if (prior.get("target"), prior.get("stop_at_target"), prior.get("eval_episodes")) != (
            target,
            stop,
            episodes,
        ):
            continue
        cpu = prior.get("machine", {}).get("cpu", "")
        for r in prior.get("runs", []):
            done[(r["variant"], r["seed"], r.get("config_digest"))] = {
                **r,
                "measured_on": r.get("measured_on", cpu),
            }
    out = {}
    for k, job in enumerate(jobs):
        earlier = done.get((job.variant.name, job.seed, config_digest(job.config)))
        if earlier is not None and (not episodes or "held_out_episodes" in earlier):
            out[k] = {**earlier, "carried": True}
    return out


def row(job: Job, evaluation: dict[str, Any] | None) -> dict[str, Any]:
    steps = int(job.last["step"]) if job.last else 0
    wall = (job.last["time"] - job.launched) if job.last and "time" in job.last else None
    ended = job.ended or job.launched + (wall or 0.0)
    updates = max(0, steps - job.config.learning_starts) * updates_per_step(job.config)
    out: dict[str, Any] = {
        "variant": job.variant.name,
        "seed": job.seed,
        "steps_to_target": None if job.reached is None else int(job.reached["step"]),
        "wall_to_target_s": None
        if job.reached is None or job.reached["wall_s"] is None
        else round(job.reached["wall_s"], 1),
        "last_validation_step": steps,
        "env_steps_per_s": None if not wall else round(steps / wall, 1),
        "updates_per_s": None if not wall else round(updates / wall, 1),
        "stopped_at_target": job.stopped,
        "train_wall_s": round(ended - job.launched, 1),
        "resumed": job.resumed,
        "load_1min_mean": round(statistics.fmean(job.loads), 2) if job.loads else None,
        "config": job.config_path.name,
        "config_digest": config_digest(job.config),
    }
    if evaluation is not None:
        n = int(evaluation["episodes"])
        s, c = int(evaluation["successes"]), int(evaluation["collisions"])
        out.update(
            held_out_episodes=n,
            held_out_successes=s,
            held_out_collisions=c,
            held_out_success_ci95=list(wilson_interval(s, n)),
            held_out_collision_ci95=list(wilson_interval(c, n)),
        )
    return out


def seed_spread(held: list[dict[str, Any]]) -> dict[str, Any]:
    """Over the seeds of one variant (Agarwal et al. 2021): the IQM of the held-out success
    rates with a percentile-bootstrap interval, the worst seed, how many seeds reach 95 %
    success, and the worst seed's collision rate."""
    if not held:
        return {}
    success = [r["held_out_successes"] / r["held_out_episodes"] for r in held]
    collision = [r["held_out_collisions"] / r["held_out_episodes"] for r in held]
    return {
        "iqm_success": iqm(success),
        "iqm_success_ci95": list(bootstrap_interval(success)),
        "worst_seed_success": min(success),
        "seeds_at_or_above_95": sum(rate >= 0.95 for rate in success),
        "worst_seed_collision": max(collision),
    }


def summary(rows: list[dict[str, Any]], variants: list[Variant]) -> list[dict[str, Any]]:
    """Per variant: medians over seeds (a seed that never reached the target counts as
    slower than any that did: its time is None and the median is of the rest, with the
    count of misses beside it), and the ratio of the median wall-clock to the baseline's."""
    out = []
    for variant in variants:
        mine = [r for r in rows if r["variant"] == variant.name]
        walls = [r["wall_to_target_s"] for r in mine if r["wall_to_target_s"] is not None]
        steps = [r["steps_to_target"] for r in mine if r["steps_to_target"] is not None]
        sps = [r["env_steps_per_s"] for r in mine if r["env_steps_per_s"]]
        ups = [r["updates_per_s"] for r in mine if r["updates_per_s"] is not None]
        held = [r for r in mine if "held_out_episodes" in r]
        n = sum(r["held_out_episodes"] for r in held)
        s = sum(r["held_out_successes"] for r in held)
        c = sum(r["held_out_collisions"] for r in held)
        out.append(
            {
                "variant": variant.name,
                "changes": variant.changes,
                "env": variant.env,
                "seeds": len(mine),
                "missed_target": len(mine) - len(walls),
                "median_wall_to_target_s": statistics.median(walls) if walls else None,
                "median_steps_to_target": statistics.median(steps) if steps else None,
                "median_env_steps_per_s": statistics.median(sps) if sps else None,
                "median_updates_per_s": statistics.median(ups) if ups else None,
                "held_out_success": s / n if n else None,
                "held_out_success_ci95": list(wilson_interval(s, n)) if n else None,
                "held_out_collision": c / n if n else None,
                **seed_spread(held),
            }
        )
    base = out[0]["median_wall_to_target_s"] if out else None
    for entry in out:
        wall = entry["median_wall_to_target_s"]
        entry["wall_ratio_to_baseline"] = round(wall / base, 3) if wall and base else None
    return out


def portable_word(word: str) -> str:
    """A command-line word as the JSON may keep it: an absolute path relative to the working
    folder when under it, else only its name (no machine's folders in a committed result)."""
    if not word.startswith("/"):
        return word
    path = Path(word)
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return path.name


def cfrs_command(args: str) -> str:
    """``cfrs SUBCOMMAND ...`` of a process's command line (no interpreter or install path,
    `portable_word` paths), or "" for a process that is not a cfrs command (or is this
    benchmark)."""
    words = args.split()
    for k, word in enumerate(words):
        if Path(word).name in ("cfrs", "cfrs.cli") and k + 1 < len(words):
            return " ".join(["cfrs", *map(portable_word, words[k + 1 :])])[:160]
    return ""


def machine() -> dict[str, Any]:
    model = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        model = next(
            (
                line.split(":", 1)[1].strip()
                for line in cpuinfo.read_text().splitlines()
                if line.startswith("model name")
            ),
            "",
        )
    beside = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    others = [command for line in beside.splitlines() if (command := cfrs_command(line))]
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu": model,
        "cores": os.cpu_count(),
        "cfrs_processes_at_start": others,
    }


def text_table(rows: list[dict[str, Any]], totals: list[dict[str, Any]]) -> str:
    def fmt(v, unit=""):
        return "never" if v is None else f"{v:g}{unit}"

    def held(r):
        if r.get("held_out_episodes") is None and r.get("held_out_success") is None:
            return "-"
        if "held_out_episodes" in r:
            lo, hi = r["held_out_success_ci95"]
            return (
                f"{r['held_out_successes']}/{r['held_out_episodes']} [{lo:.3f}, {hi:.3f}], "
                f"{r['held_out_collisions']} coll."
            )
        lo, hi = r["held_out_success_ci95"]
        rate, collided = r["held_out_success"], r["held_out_collision"]
        return f"{rate:.3f} [{lo:.3f}, {hi:.3f}], coll. {collided:.3f}"

    lines = [
        "| variant | seed | env steps/s | updates/s | steps to target | wall to target "
        "| held out |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['seed']} | {fmt(r['env_steps_per_s'])} | "
            f"{fmt(r['updates_per_s'])} | {fmt(r['steps_to_target'])} | "
            f"{fmt(r['wall_to_target_s'], ' s')} | {held(r)} |"
        )
    for t in totals:
        factor = t["wall_ratio_to_baseline"]
        ratio = "" if factor is None else f" ({factor:g}x)"
        lines.append(
            f"| **{t['variant']}** (median; {t['missed_target']} missed) | all | "
            f"{fmt(t['median_env_steps_per_s'])} | {fmt(t['median_updates_per_s'])} | "
            f"{fmt(t['median_steps_to_target'])} | "
            f"{fmt(t['median_wall_to_target_s'], ' s')}{ratio} | {held(t)} |"
        )
    return "\n".join(lines)


def run(
    recipe: Path,
    variants: list[Variant],
    seeds: list[int],
    out: Path,
    *,
    parallel: int = 2,
    target: float = 0.9,
    stop: bool = False,
    eval_episodes: int = 200,
    note: str = "",
    priors: list[dict[str, Any]] = (),
    on_progress=None,
) -> dict[str, Any]:
    """Train every (variant, seed), read its time to `target`, evaluate the kept models:
    the result the JSON holds (`benchmarks/seed_sweep.py` runs it with one variant). The
    jobs that `priors` (earlier results) already measured are carried, not run;
    ``on_progress(result)`` gets the result so far after training and after each evaluation,
    so what is measured survives a machine that goes before the sweep ends."""
    if not recipe.is_file():
        raise SystemExit(f"--config {recipe}: no such file")
    if len({v.name for v in variants}) != len(variants):
        raise SystemExit("--variant: two variants have the same NAME")
    host = machine()
    jobs = [
        Job(v, seed, job_config(recipe, v, seed, out), out / f"{v.name}__{seed}.toml")
        for seed in seeds
        for v in variants
    ]
    carried = carry(jobs, list(priors), target, stop, eval_episodes)
    todo = [job for k, job in enumerate(jobs) if k not in carried]
    train_all(todo, parallel, target, stop)

    def result(evaluations: dict[int, dict[str, Any]]) -> dict[str, Any]:
        fresh = iter(row(job, evaluations.get(k)) for k, job in enumerate(todo))
        rows = [carried[k] if k in carried else next(fresh) for k in range(len(jobs))]
        return {
            "recipe": str(recipe),
            "target": target,
            "stop_at_target": stop,
            "eval_episodes": eval_episodes,
            "seeds": seeds,
            "parallel": parallel,
            "machine": host,
            "note": note,
            "runs": rows,
            "variants": summary(rows, variants),
        }

    report = on_progress or (lambda _: None)
    report(result({}))
    evaluations = {}
    if eval_episodes:
        evaluations = evaluate_all(
            todo, eval_episodes, parallel, on_result=lambda done: report(result(done))
        )
    return result(evaluations)


def write_result(path: Path, result: dict[str, Any]) -> None:
    """The result JSON, atomically (a partial one while the benchmark runs)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=2) + "\n")


def read_priors(paths: list[Path] | None) -> list[dict[str, Any]]:
    """The earlier results --carry names; one that cannot be read is refused by name."""
    priors = []
    for path in paths or []:
        try:
            priors.append(json.loads(path.read_text()))
        except (OSError, ValueError) as error:
            raise SystemExit(f"--carry {path}: not a readable result JSON ({error})") from None
    return priors


def parse_seeds(text: str) -> list[int]:
    """``0,1,2`` or ``0-9`` (or a mix: ``0-4,7``)."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        first, _, last = part.partition("-")
        try:
            seeds += list(range(int(first), int(last or first) + 1))
        except ValueError:
            raise SystemExit(f"--seeds: {part!r} is not a seed or a range A-B") from None
    return seeds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", type=Path, required=True, help="the recipe (a TrainConfig TOML)")
    p.add_argument("--variant", action="append", required=True, help="NAME: CHANGES (repeat)")
    p.add_argument("--seeds", default="0,1,2", help="0,1,2 or 0-9")
    p.add_argument("--parallel", type=int, default=2, help="runs (and evaluations) at once")
    p.add_argument("--target", type=float, default=0.9, help="validation success to reach")
    p.add_argument("--stop-at-target", action="store_true", help="stop a run once it reaches it")
    p.add_argument("--eval-episodes", type=int, default=200, help="held-out episodes; 0: none")
    p.add_argument("--out", type=Path, default=Path("runs/time_to_success"))
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--note", default="", help="what else ran on the machine (for the JSON)")
    p.add_argument(
        "--carry", type=Path, action="append", help="an earlier JSON: its jobs are kept (repeat)"
    )
    args = p.parse_args()
    result = run(
        args.config,
        [parse_variant(v) for v in args.variant],
        parse_seeds(args.seeds),
        args.out,
        parallel=args.parallel,
        target=args.target,
        stop=args.stop_at_target,
        eval_episodes=args.eval_episodes,
        note=args.note,
        priors=read_priors(args.carry),
        on_progress=lambda partial: write_result(args.json, partial),
    )
    write_result(args.json, result)
    print(text_table(result["runs"], result["variants"]))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
