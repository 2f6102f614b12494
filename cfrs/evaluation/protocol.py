"""`cfrs protocol`: the paper's evaluation tables (Zhao et al. 2024, Section 5.1).

The paper trains baseline DDPG (state observations) on each trajectory segment, BS1 reach,
BS2 transfer, BS3 return, and the end-to-end DDPG (RGB-D images) on each segment (ETE1-ETE3)
and on the full task (ETE0). BS0, the baseline for the full task, is never run: "its
experimental results [are] determined solely using the data from BS1, BS2, and BS3", its
time being the sum of the three segments' and its success and collision rates their average.
Figure 9 compares time, success and collision; Table 6 gives success by obstacle count.

Each entry is a `cfrs eval` JSON or a `cfrs train` run folder (its eval.json). Rates and
their 95 % Wilson intervals are recomputed from the per-episode records. The training time
(Figure 9's time: "despite a slight increase in training time") is the wall time of the
training call stored in the run's model.zip; a resumed run stores only its last session's, so
it is reported as unknown (None) rather than guessed, as is any time no file records.

Table 6 pools episodes by obstacle count: baseline pools BS1-BS3 (each baseline episode is
one segment), end-to-end uses ETE0 where given (the full task is what the paper's end-to-end
model does) and otherwise pools ETE1-ETE3.

Output (atomic): ``{out}/protocol.json`` and ``{out}/protocol.md``; the markdown is printed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError, UsageError
from cfrs.evaluation.stats import outcome_rates
from cfrs.policies import POLICIES
from cfrs.saved_runs.envs import env_segments

LABELS: dict[str, tuple[str, str]] = {
    "BS1": ("reach", "state"),
    "BS2": ("transfer", "state"),
    "BS3": ("return", "state"),
    "ETE1": ("reach", "rgbd"),
    "ETE2": ("transfer", "rgbd"),
    "ETE3": ("return", "rgbd"),
    "ETE0": ("full", "rgbd"),
}
"""Label -> (segment, observation mode) the paper trains it on."""
BASELINE_SEGMENTS = ("BS1", "BS2", "BS3")
END_TO_END_SEGMENTS = ("ETE1", "ETE2", "ETE3")
PAPER_ETE0 = {"episodes": 2000, "success_rate": 0.901, "collision_rate": 0.057}
"""ETE0 in the paper's test scenarios (Section 5.1; 2000 episodes)."""
PAPER_TABLE6 = {
    "baseline": {3: 0.892, 4: 0.765, 5: 0.643, 6: 0.562, 7: 0.513},
    "end-to-end": {3: 0.940, 4: 0.931, 5: 0.924, 6: 0.901, 7: 0.876},
}
"""Table 6: success rate by obstacle count."""
PAPER_TABLE5 = {
    "algorithm": "ddpg",
    "total_steps": 400_000,
    "max_episode_steps": 2000,
    "learning_rate": 0.003,
    "gamma": 0.99,
    "tau": 0.005,
    "batch_size": 64,
    "noise": "ou",
    "epsilon": 0.9,
}
"""Table 5's learner, as TrainConfig fields (OU noise with mu 0, theta 0.2)."""
RESUME_SLACK_S = 1.0
"""Clock slack (s, plus 1 %) allowed between metrics.jsonl's episode span and model.zip's
training time before a run counts as resumed."""


@dataclass(frozen=True)
class ProtocolConfig:
    """Tabulate the paper's Figure 9 and Table 6 from evaluations of BS1-3 and ETE0-3."""

    bs1: Path | None = None
    """Baseline on segment 1 (reach, obs_mode state): a `cfrs eval` JSON or a run folder."""
    bs2: Path | None = None
    """Baseline on segment 2 (transfer, obs_mode state): eval JSON or run folder."""
    bs3: Path | None = None
    """Baseline on segment 3 (return, obs_mode state): eval JSON or run folder."""
    ete0: Path | None = None
    """End-to-end on the full task (cfrs/TextileFull-v0, obs_mode rgbd): eval JSON or run
    folder."""
    ete1: Path | None = None
    """End-to-end on segment 1 (reach, obs_mode rgbd): eval JSON or run folder."""
    ete2: Path | None = None
    """End-to-end on segment 2 (transfer, obs_mode rgbd): eval JSON or run folder."""
    ete3: Path | None = None
    """End-to-end on segment 3 (return, obs_mode rgbd): eval JSON or run folder."""
    out: Path = Path("runs/protocol")
    """Folder that receives protocol.json and protocol.md."""

    def __post_init__(self) -> None:
        if not self.entries():
            flags = ", ".join(f"--{label.lower()}" for label in LABELS)
            raise ConfigError(f"protocol: give at least one of {flags}")

    def entries(self) -> dict[str, Path]:
        """The given entries by label, in LABELS order."""
        given = {f.name: getattr(self, f.name) for f in fields(self)}
        return {label: given[label.lower()] for label in LABELS if given[label.lower()]}


# ---- loading --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Training:
    """What the run folder says about how the evaluated model was trained."""

    seconds: float | None
    """Wall time of training (s); None where no file records it for the whole run."""
    env_steps: int | None
    """Env steps (agent decisions) the evaluated model was trained for."""
    note: str = ""
    """Why `seconds` is None, when it is."""


@dataclass(frozen=True)
class Entry:
    """One labelled evaluation, records reduced to what the tables need."""

    label: str
    source: Path
    env_id: str
    obs_mode: str | None
    """None where the file does not say (a trained policy whose run folder is gone)."""
    policy: str
    algorithm: str | None
    reward: str | None
    finisher: str | None
    learning_aids: list[str] | None
    """Privileged aids of a trained run (`train_config.learning_aids`; [] none); None: not known."""
    episodes: list[dict[str, Any]]
    """Per episode: success, collision, steps, wall_s (or None), n_obstacles (or None)."""
    training: Training


def _is_run_folder(path: Path) -> bool:
    return path.is_dir() and (path / "config.toml").is_file()


def _run_folder_of(policy: Path) -> Path | None:
    """The run folder a trained policy names: the folder itself, or the one holding its model
    file (run/model.zip, run/checkpoints/step_N.npz); None once it has been moved."""
    if policy.is_file():
        policy = policy.parent.parent if policy.parent.name == "checkpoints" else policy.parent
    return policy if _is_run_folder(policy) else None


def read_training(run_dir: Path, model_file: Path | None = None) -> Training:
    """Training time and env steps of `model_file` (default: `newest_model`, which
    `load_model` loads)."""
    from cfrs.saved_runs.folder import newest_model, read_jsonl

    if model_file is None:
        model_file = newest_model(run_dir)
    if model_file is None or not model_file.is_file():
        return Training(None, None, f"{run_dir}: no model.zip or checkpoint")
    from cfrs.agents import read_checkpoint

    checkpoint = read_checkpoint(model_file)
    env_steps = checkpoint.num_timesteps
    if model_file.name != "model.zip":
        return Training(None, env_steps, f"{model_file.name}: only model.zip records a time")
    seconds = checkpoint.meta.get("train_seconds")
    if seconds is None:
        return Training(None, env_steps, f"{model_file}: records no training time")
    times = [r["time"] for r in read_jsonl(run_dir / "metrics.jsonl") if "time" in r]
    span = max(times) - min(times) if times else 0.0
    if span > seconds * 1.01 + RESUME_SLACK_S:  # one session holds all its episodes
        return Training(
            None,
            env_steps,
            f"resumed run: model.zip times its last session ({seconds:.0f} s) only; "
            f"metrics.jsonl spans {span:.0f} s including pauses",
        )
    return Training(float(seconds), env_steps)


def _read_json(label: str, path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{label}: cannot read {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{label}: {path} is not JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("records"), list):
        raise UsageError(f"{label}: {path} is not an evaluation (no records list)")
    if not data["records"]:
        raise UsageError(f"{label}: {path} holds no episodes")
    return data


def _trained_settings(data: dict[str, Any]) -> dict[str, Any]:
    """obs_mode, algorithm, reward, finisher and learning_aids of a trained policy as its
    `cfrs eval` result records them; a key it lacks stays unknown (None), never 'none'."""
    runs = data.get("trained")
    settings: dict[str, Any] = {}
    if isinstance(runs, list) and len(runs) == 1 and isinstance(runs[0], dict):
        settings.update({k: runs[0].get(k) for k in ("obs_mode", "algorithm", "reward")})
    for key in ("finisher", "learning_aids"):
        if key in data:
            settings[key] = data[key]
    return settings


def load_entry(label: str, path: str | Path) -> Entry:
    """The evaluation at `path` (eval JSON or run folder), checked against `label`."""
    from cfrs.saved_runs.train_config import learning_aids, read_run_config

    flag, path = label.lower(), Path(path)
    if not path.exists():
        raise ConfigError(f"{flag}: {path} does not exist")
    run_dir = None
    source = path
    if path.is_dir():
        if not _is_run_folder(path):
            raise ConfigError(f"{flag}: {path} is not a run folder (no config.toml)")
        run_dir, source = path, path / "eval.json"
        if not source.is_file():
            raise ConfigError(
                f"{flag}: {source} does not exist (final_eval_episodes 0, or training "
                "unfinished); run `cfrs eval --policy` on the folder instead"
            )
    data = _read_json(flag, source)

    model_file, no_run = None, f"{source} names no run folder"
    if "policy" in data:  # cfrs eval
        policy = str(data["policy"])
        trained = policy not in POLICIES
        if trained:
            run_dir = _run_folder_of(Path(policy))
            model_file = Path(policy) if Path(policy).is_file() else None
            no_run = f"run folder {policy} not found"
        else:
            no_run = f"{policy} is a builtin policy, not trained"
        # a trained policy runs in its own env, whatever the eval config says; what its model
        # file recorded about its training is in the result (`evaluate.training_settings`)
        settings = data.get("config", {}) if not trained else _trained_settings(data)
        n_default = None  # every record names its obstacle count
    elif "run" in data:  # cfrs train's eval.json: the run's settings and obstacle count
        policy = "trained"
        if run_dir is None and _is_run_folder(source.parent):
            run_dir = source.parent
        settings, n_default = data, None  # data["learning_aids"] since session 3
    else:
        raise UsageError(f"{flag}: {source} is neither a cfrs eval nor a cfrs train result")
    if run_dir is not None:
        run = read_run_config(run_dir)
        settings = {k: getattr(run, k) for k in ("obs_mode", "algorithm", "reward", "finisher")}
        settings["learning_aids"] = learning_aids(run)
        n_default = run.n_obstacles

    env_id, obs_mode = str(data.get("env_id")), settings.get("obs_mode")
    segment, wanted_obs = LABELS[label]
    segments = env_segments()
    if segments.get(env_id) != segment:
        wanted_id = next(i for i, s in segments.items() if s == segment)
        raise ConfigError(
            f"{flag}: {source} evaluates {env_id} (segment {segments.get(env_id)}); "
            f"{label} is the {segment} segment ({wanted_id})"
        )
    if obs_mode is not None and obs_mode != wanted_obs:
        raise ConfigError(f"{flag}: {source} uses obs_mode {obs_mode}; {label} needs {wanted_obs}")

    try:
        episodes = [
            {
                "success": bool(r["success"]),
                "collision": bool(r["collision"]),
                "steps": int(r["steps"] if "steps" in r else r["length"]),
                "wall_s": r.get("wall_s"),
                "n_obstacles": r.get("n_obstacles", n_default),
            }
            for r in data["records"]
        ]
    except (KeyError, TypeError) as exc:
        raise UsageError(f"{flag}: {source}: a record lacks {exc}") from None
    if run_dir is None:
        training = Training(None, None, no_run)
    else:
        training = read_training(run_dir, model_file)
    return Entry(
        label=label,
        source=source,
        env_id=env_id,
        obs_mode=obs_mode,
        policy=policy,
        algorithm=settings.get("algorithm"),
        reward=settings.get("reward"),
        finisher=settings.get("finisher"),
        learning_aids=settings.get("learning_aids"),
        episodes=episodes,
        training=training,
    )


# ---- tables ---------------------------------------------------------------------------------


def _mean(values: list[Any]) -> float | None:
    return None if not values or any(v is None for v in values) else sum(values) / len(values)


def entry_row(entry: Entry) -> dict[str, Any]:
    """One Figure 9 row: rates, means per episode, training time and steps."""
    return {
        "label": entry.label,
        "derived": False,
        "source": str(entry.source),
        "env_id": entry.env_id,
        "segment": LABELS[entry.label][0],
        "obs_mode": entry.obs_mode,
        "policy": entry.policy,
        "algorithm": entry.algorithm,
        "reward": entry.reward,
        "finisher": entry.finisher,
        "learning_aids": entry.learning_aids,
        **outcome_rates(entry.episodes),
        "mean_steps": _mean([e["steps"] for e in entry.episodes]),
        "mean_episode_wall_s": _mean([e["wall_s"] for e in entry.episodes]),
        "training_time_s": entry.training.seconds,
        "env_steps_trained": entry.training.env_steps,
        "training_note": entry.training.note,
    }


def _sum(values: list[Any]) -> float | None:
    return None if any(v is None for v in values) else sum(values)


def derive_bs0(rows: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """BS0 the paper's way: times and steps of BS1-BS3 summed, their rates averaged.

    Not measured, so it has no episode count and no interval. None unless all three exist.
    """
    if not all(label in rows for label in BASELINE_SEGMENTS):
        return None
    parts = [rows[label] for label in BASELINE_SEGMENTS]
    return {
        "label": "BS0",
        "derived": True,
        "derived_from": list(BASELINE_SEGMENTS),
        "segment": "full",
        "obs_mode": "state",
        "episodes": None,
        "success_rate": sum(p["success_rate"] for p in parts) / 3,
        "success_ci95": None,
        "collision_rate": sum(p["collision_rate"] for p in parts) / 3,
        "collision_ci95": None,
        "mean_steps": _sum([p["mean_steps"] for p in parts]),
        "mean_episode_wall_s": _sum([p["mean_episode_wall_s"] for p in parts]),
        "training_time_s": _sum([p["training_time_s"] for p in parts]),
        "env_steps_trained": _sum([p["env_steps_trained"] for p in parts]),
    }


def obstacle_table(entries: dict[str, Entry]) -> dict[str, Any]:
    """Table 6: success by obstacle count, baseline (BS1-BS3 pooled) and end-to-end (ETE0,
    else ETE1-ETE3 pooled). Cells hold counts, rate and interval; missing counts are absent."""
    end_to_end = ("ETE0",) if "ETE0" in entries else END_TO_END_SEGMENTS
    table: dict[str, Any] = {"columns": [], "rows": {}, "left_out": 0}
    counts: set[int] = set()
    for name, labels in (("baseline", BASELINE_SEGMENTS), ("end-to-end", end_to_end)):
        used = [label for label in labels if label in entries]
        if not used:
            continue
        pooled = [e for label in used for e in entries[label].episodes]
        table["left_out"] += sum(e["n_obstacles"] is None for e in pooled)
        by_count: dict[int, list[dict[str, Any]]] = {}
        for e in pooled:
            if e["n_obstacles"] is not None:
                by_count.setdefault(int(e["n_obstacles"]), []).append(e)
        cells = {}
        for n, group in sorted(by_count.items()):
            r = outcome_rates(group)
            cells[str(n)] = {k: r[k] for k in ("episodes", "successes", "success_rate")}
            cells[str(n)]["success_ci95"] = r["success_ci95"]
        table["rows"][name] = {"from": used, "cells": cells}
        counts |= set(by_count)
    table["columns"] = sorted(counts)
    return table


def tabulate(config: ProtocolConfig) -> dict[str, Any]:
    """The protocol result (written as protocol.json)."""
    entries = {label: load_entry(label, path) for label, path in config.entries().items()}
    rows = {label: entry_row(entry) for label, entry in entries.items()}
    return {
        "entries": rows,
        "bs0": derive_bs0(rows),
        "obstacle_table": obstacle_table(entries),
        "paper": {
            "ETE0": PAPER_ETE0,
            "table6": {k: {str(n): v for n, v in row.items()} for k, row in PAPER_TABLE6.items()},
        },
        "notes": {
            "bs0": "derived from BS1-BS3 as in the paper, not measured: training time, steps, "
            "episode wall time and env steps summed; success and collision rates averaged",
            "training_time": "wall time of training recorded in model.zip (train_seconds); "
            "unknown (null, '–') where no file records it for the whole run",
            "table6": "baseline pools BS1-BS3 episodes; end-to-end uses ETE0 where given, "
            "else pools ETE1-ETE3",
        },
    }


# ---- markdown -------------------------------------------------------------------------------


def _pct(rate: float | None) -> str:
    return "–" if rate is None else f"{100 * rate:.1f} %"


def _rate_ci(rate: float | None, ci: list[float] | None) -> str:
    if ci is None:
        return _pct(rate)
    return f"{_pct(rate)} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _num(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:,.{digits}f}"


def to_markdown(result: dict[str, Any]) -> str:
    """protocol.md: Figure 9's comparison and Table 6, the paper's numbers alongside."""
    rows = result["entries"]
    order = [*BASELINE_SEGMENTS, "BS0", *END_TO_END_SEGMENTS, "ETE0"]
    lines = [
        "# Evaluation protocol (Zhao et al. 2024, Section 5.1)",
        "",
        "## Baseline vs end-to-end (Figure 9)",
        "",
        "| run | segment | obs | episodes | success [95 % CI] | collision [95 % CI] "
        "| mean steps | s / episode | training time (s) | env steps trained |",
        "|---|---|---|---:|---|---|---:|---:|---:|---:|",
    ]
    for label in order:
        row = result["bs0"] if label == "BS0" else rows.get(label)
        if row is None:
            continue
        name = "BS0 (derived)" if row["derived"] else label
        episodes = "–" if row["episodes"] is None else str(row["episodes"])
        lines.append(
            f"| {name} | {row['segment']} | {row['obs_mode'] or '?'} | {episodes} "
            f"| {_rate_ci(row['success_rate'], row['success_ci95'])} "
            f"| {_rate_ci(row['collision_rate'], row['collision_ci95'])} "
            f"| {_num(row['mean_steps'], 1)} | {_num(row['mean_episode_wall_s'], 2)} "
            f"| {_num(row['training_time_s'], 1)} | {_num(row['env_steps_trained'], 0)} |"
        )
    paper = result["paper"]["ETE0"]
    lines += [
        f"| ETE0 (paper) | full | rgbd | {paper['episodes']} | {_pct(paper['success_rate'])} "
        f"| {_pct(paper['collision_rate'])} | – | – | – | – |",
        "",
    ]
    if result["bs0"] is not None:
        lines.append(f"BS0 is {result['notes']['bs0']}.")
    lines.append(f"Training time: {result['notes']['training_time']}.")
    lines += ["", "Sources:", ""]
    for label in order:
        row = rows.get(label)
        if row is None:
            continue
        what = ", ".join(
            f"{key} {row[key]}"
            for key in ("policy", "algorithm", "reward", "finisher")
            if row[key] is not None
        )
        aids = row.get("learning_aids")
        if aids:
            what += f", learning aids {' '.join(aids)} (not the paper's method)"
        elif aids is None and row["policy"] not in POLICIES:  # trained, but how is not known
            what += ", learning aids unknown (not known to be the paper's method)"
        note = f"; training time unknown: {row['training_note']}" if row["training_note"] else ""
        lines.append(f"- {label}: `{row['source']}` ({row['env_id']}; {what}){note}")

    table = result["obstacle_table"]
    columns = table["columns"]
    paper6 = result["paper"]["table6"]
    shown = sorted(set(columns) | {int(n) for n in paper6["baseline"]})
    lines += [
        "",
        "## Success rate by obstacle count (Table 6)",
        "",
        "| obstacles | " + " | ".join(map(str, shown)) + " |",
        "|---|" + "---:|" * len(shown),
    ]
    for name in ("baseline", "end-to-end"):
        row = table["rows"].get(name)
        if row is not None:
            cells = []
            for n in shown:
                cell = row["cells"].get(str(n))
                cells.append(
                    "–"
                    if cell is None
                    else f"{cell['success_rate']:.3f} ({cell['successes']}/{cell['episodes']})"
                )
            lines.append(f"| {name} ({', '.join(row['from'])}) | " + " | ".join(cells) + " |")
        ref = [f"{paper6[name][str(n)]:.3f}" if str(n) in paper6[name] else "–" for n in shown]
        lines.append(f"| {name} (paper) | " + " | ".join(ref) + " |")
    lines += ["", f"Cells: success rate (successes/episodes). {result['notes']['table6']}."]
    if table["left_out"]:
        lines.append(f"{table['left_out']} episodes without an obstacle count are left out.")
    return "\n".join(lines) + "\n"


def main(config: ProtocolConfig) -> int:
    """`cfrs protocol`: tabulate, write protocol.json and protocol.md, print the markdown."""
    result = tabulate(config)
    markdown = to_markdown(result)
    out = Path(config.out)
    atomic_write_text(out / "protocol.json", json.dumps(result, indent=1, allow_nan=False) + "\n")
    atomic_write_text(out / "protocol.md", markdown)
    print(markdown, end="")
    print(f"wrote {out / 'protocol.json'} and {out / 'protocol.md'}")
    return 0
