"""`cfrs reproduce`: the paper's whole experimental section by one command.

Plans every trial of a scale (`cfrs.sweeps.trials`; with ``cell = "cluttered"`` issue 28's
experiment in the cluttered cell, `cfrs.sweeps.clutter_trials`), runs the missing ones, in
a local process pool (``workers`` at a time, one torch and one XLA thread each) or as Ray
tasks on a cluster (``ray``), and writes the report (`cfrs.sweeps.reproduce_report`, or
`cfrs.sweeps.clutter_report`). Each trial runs in its own folder under ``storage``
(`cfrs.sweeps.trial_runner`): finished trials are skipped, partial ones resume from their
last checkpoint, a failed one is reported and never stops the others. A trial that
evaluates the runs of others (a chain) starts once they are done, and fails with the reason
when one of them failed. Kill the command at any moment and run it again: it carries on.

Progress, on stdout: one line per trial as it is queued, runs (env steps, steps/s, ETA),
finishes or fails (the reason), and a total line with the sweep's ETA.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError
from cfrs.saved_runs.folder import read_jsonl
from cfrs.sweeps import trial_runner as runner
from cfrs.sweeps.clutter_trials import CLUTTER_ARMS, clutter_plan
from cfrs.sweeps.trials import (
    ARMS,
    CLUTTER_LABELS,
    LABELS,
    DistillTrial,
    Planned,
    Trial,
    estimate_seconds,
    makespan,
    plan,
)

CELLS = ("paper", "cluttered")

THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MUJOCO_GL": "egl",
    "PYOPENGL_PLATFORM": "egl",
}
"""Environment of every worker: one BLAS thread, headless rendering."""
XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false"
"""XLA_FLAGS of every worker: JAX (SBX) without Eigen's thread pool (one compute thread)."""


@dataclass(frozen=True)
class ReproduceConfig:
    """Reproduce the paper's Section 5 (Fig. 9, Table 6, Figs. 10-11), or the cluttered
    cell's reward ablation and Table 6 (--cell cluttered): plan, train what is missing,
    evaluate on held-out layouts at 3-7 obstacles, write report.md and figures."""

    scale: Literal["smoke", "cpu", "paper"] = "smoke"
    """smoke: the whole pipeline in minutes, numbers meaningless; cpu: a working day on 2
    cores (the cluttered cell: about 36 h); paper: Table 5's budgets (400 k steps, 5 seeds,
    2000 evaluation episodes; the cluttered cell: the recipes' own, 5 seeds, 2000 episodes)."""
    cell: Literal["paper", "cluttered"] = "paper"
    """paper: the paper's experiments in its cell (BS1-BS3, ETE0-ETE3); cluttered: issue
    28's in the cluttered cell (configs/clutter_*.toml): the reward ablation URS, UFRS, CFRS
    with phase goals per segment (CL1-CL3), CFRS with all obstacles in the state, the full
    task as a chain of each seed's CFRS runs (CL0), an RGB-D student distilled from each
    seed's obstacle-set reach (CE1, Table 6's end-to-end row), the blind route follower and
    OMPL."""
    out: Path | None = None
    """Folder of report.md, results.json, plan.json and the figures; unset: runs/reproduce
    (paper cell) or runs/reproduce_clutter (cluttered cell)."""
    storage: str | None = None
    """Folder of the trial folders (on a cluster: one every node mounts); unset: OUT/trials."""
    workers: int = 0
    """Trials run at once by the local process pool; 0: the number of CPU cores."""
    dry_run: bool = False
    """List the trials with their state and estimated times, and stop."""
    report_only: bool = False
    """Train nothing: write the report from the trials done so far (an interim report of a
    sweep still under way; the missing trials show as not run)."""
    ray: str | None = None
    """Run the trials as Ray tasks: auto (the cluster this machine belongs to) or a Ray
    address; unset: the local process pool. Needs `pip install cfrs[ray]`."""
    configs: Path = Path("configs")
    """Folder of the shipped recipes (cfrs_{reach,transfer,return}.toml, ete_reach*.toml;
    clutter_{reach,transfer,return}.toml)."""
    labels: tuple[str, ...] = ()
    """Run only these labels (BS1-BS3, ETE0-ETE3; cluttered: CL1-CL3, CL0, CE1); empty: all.
    A chain (CL0) brings the runs it chains, a student (CE1) its teacher. The report and
    plan.json still cover the whole plan, with what is not done marked so."""
    arms: tuple[str, ...] = ()
    """Run only these reward arms (urs, ufrs, cfrs, urs_pg, ufrs_pg, cfrs_pg; cluttered:
    urs_pg, ufrs_pg, cfrs_pg, cfrs_pg_all, student, chain, route, ompl); empty: all."""
    seeds: tuple[int, ...] = ()
    """Run only the trials of these seeds (0-4; the route follower and OMPL, which have no
    seed, are kept); empty: all. With --labels CE1 --seeds 1: one student and its teacher."""
    adopt: tuple[str, ...] = ()
    """Glob patterns of finished `cfrs train` (or `cfrs distill`) runs to use as trials
    instead of training them: each run is copied into the trial whose learning config it
    matches field for field (`cfrs.sweeps.adopt`); a run that matches none is listed with
    the difference."""
    progress_every: float = 15.0
    """Seconds between progress lines of running trials."""

    def __post_init__(self) -> None:
        if self.cell not in CELLS:
            raise ConfigError(f"cell: {self.cell!r} is not one of {', '.join(CELLS)}")
        if self.out is None:  # each cell its own folder: a report never overwrites the other's
            default = "runs/reproduce_clutter" if self.cell == "cluttered" else "runs/reproduce"
            object.__setattr__(self, "out", Path(default))
        if self.workers < 0:
            raise ConfigError(f"workers: must be >= 0, got {self.workers}")
        if self.progress_every <= 0:
            raise ConfigError(f"progress_every: must be > 0, got {self.progress_every}")
        if self.storage is not None and "://" in self.storage:
            raise ConfigError(
                f"storage: {self.storage!r} is a URI; give a path on a file system every "
                "node mounts (NFS, a cluster file system); object stores are not supported"
            )
        if any(s < 0 for s in self.seeds):
            raise ConfigError(f"seeds: must be >= 0, got {list(self.seeds)}")
        labels, arms = (LABELS, ARMS) if self.cell == "paper" else (CLUTTER_LABELS, CLUTTER_ARMS)
        for name, values, known in (("labels", self.labels, labels), ("arms", self.arms, arms)):
            unknown = [v for v in values if v not in known]
            if unknown:
                raise ConfigError(
                    f"{name}: unknown {unknown} in the {self.cell} cell; known: {', '.join(known)}"
                )

    def storage_path(self) -> Path:
        """The trial folders' root, absolute: a Ray worker's working directory is not ours."""
        path = Path(self.storage) if self.storage is not None else self.out / "trials"
        return path.absolute()

    def worker_count(self) -> int:
        return self.workers or os.cpu_count() or 1


def selected_plan(config: ReproduceConfig) -> list[Planned]:
    """The cell's plan at the scale, filtered by ``labels``, ``arms`` and ``seeds``, with the
    trials that a chosen one depends on (a chain's runs, a student's teacher), in plan order."""
    if config.cell == "cluttered":
        trials = clutter_plan(config.scale, config.configs)
    else:
        trials = list(plan(config.scale, config.configs))
    chosen = {
        t.trial_id
        for t in trials
        if (not config.labels or t.label in config.labels)
        and (not config.arms or t.arm in config.arms)
        and (not config.seeds or t.seed is None or t.seed in config.seeds)
    }
    needed = chosen | {d.trial_id for t in trials if t.trial_id in chosen for d in t.depends}
    return [t for t in trials if t.trial_id in needed]


def runs_to_restore(trials: list[Planned], storage: Path) -> dict[str, list[str]]:
    """Done training trials whose run folder this machine lacks while a trial still to run
    needs their model (a chain its runs, a student its teacher): trial id -> the folder names
    of the trials that need it. A sweep spread over machines keeps only the numbers of a
    trial trained elsewhere, so its run is trained again here before its dependents."""
    needed: dict[str, list[str]] = {}
    for t in trials:
        if runner.trial_state(runner.trial_folder(storage, t)) == "done":
            continue
        for d in t.depends:
            folder = runner.trial_folder(storage, d)
            if isinstance(d, Trial) and runner.run_missing(folder):
                needed.setdefault(d.trial_id, []).append(t.folder_name)
    return needed


def _name(t: Planned) -> str:
    seed = "-" if t.seed is None else t.seed
    return f"{t.label:<4} {t.arm:<7} seed {seed} [{t.trial_id}]"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def dry_run_lines(
    trials: list[Planned],
    storage: Path,
    workers: int,
    adoptable: frozenset[str] = frozenset(),
) -> list[str]:
    """The plan as lines: per trial its state and estimate (of the `adoptable` ids: the
    evaluation alone), then the totals."""
    lines = []
    left = []
    restore = runs_to_restore(trials, storage)
    for t in trials:
        folder = runner.trial_folder(storage, t)
        state = "adoptable" if t.trial_id in adoptable else runner.trial_state(folder)
        state = "done, run to restore" if t.trial_id in restore else state
        done = runner.run_progress(t, runner.find_run(folder)) if state == "partial" else 0
        done = runner.run_length(t) if state == "adoptable" else done
        estimate = 0.0 if state == "done" else estimate_seconds(t, done)
        left.append(estimate)
        unit = "iteration" if isinstance(t, DistillTrial) else "step"
        what = f"{state} at {unit} {done}" if state == "partial" else state
        lines.append(
            f"{_name(t)}  {t.total_steps:>7} steps  {t.eval_episodes:>4} eval "
            f"episodes  {what:<20} est. {_duration(estimate)}"
        )
    lines.append(
        f"{len(trials)} trials, {sum(s > 0 for s in left)} to run: "
        f"{sum(left) / 3600:.2f} core-hours, about {_duration(makespan(left, workers))} on "
        f"{workers} workers (estimates for a shared 2-core CPU, cfrs.sweeps.trials)"
    )
    return lines


# ---- backends -------------------------------------------------------------------------------


def _worker_setup() -> None:
    """Pool initializer: one thread per library, and die with the sweep (Linux
    PR_SET_PDEATHSIG), so a SIGKILLed sweep leaves no orphan training behind."""
    for key, value in THREAD_ENV.items():
        os.environ.setdefault(key, value)
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {XLA_ONE_THREAD}".strip()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass  # the trial lock still keeps an orphan and a restart apart


class PoolBackend:
    """A spawn-context process pool: fresh interpreters (no forked JAX or OpenGL state)."""

    def __init__(self, workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_setup,
        )

    def submit(self, *args: Any):
        return self.pool.submit(runner.run_trial, *args)

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, dict[str, Any]]]:
        from concurrent.futures import FIRST_COMPLETED, wait

        finished, _ = wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        out = []
        for f in finished:
            try:
                out.append((f, f.result()))
            except Exception as exc:  # the worker process died (killed, out of memory)
                out.append((f, {"status": "failed", "reason": f"worker died: {exc!r}"}))
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)


class InProcessBackend(PoolBackend):
    """Threads of this process: for stand-in trials (the tests) and for debugging with a
    debugger; real trials belong in the pool, whose workers have one thread each."""

    def __init__(self, workers: int) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self.pool = ThreadPoolExecutor(max_workers=workers)


class RayBackend:
    """Ray tasks (one CPU each) on the cluster at `address`; trial folders on shared storage."""

    def __init__(self, address: str) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError("ray: Ray is not installed; pip install 'cfrs[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            ray.init(address=address, log_to_driver=False)
        env = {**THREAD_ENV, "XLA_FLAGS": XLA_ONE_THREAD}
        self.task = ray.remote(num_cpus=1, runtime_env={"env_vars": env})(runner.run_trial)

    def submit(self, *args: Any):
        return self.task.remote(*args)

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, dict[str, Any]]]:
        ready, _ = self.ray.wait(handles, num_returns=1, timeout=timeout)
        out = []
        for ref in ready:
            try:
                out.append((ref, self.ray.get(ref)))
            except Exception as exc:  # the task's worker died or the node was lost
                reason = f"ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0]}"
                out.append((ref, {"status": "failed", "reason": reason}))
        return out

    def close(self) -> None:
        pass


# ---- the sweep ------------------------------------------------------------------------------


class Progress:
    """The progress lines: per trial on each change, the running ones every few seconds."""

    def __init__(self, trials: list[Planned], storage: Path, workers: int, stream=None) -> None:
        self.trials = {t.trial_id: t for t in trials}
        self.storage, self.workers = storage, workers
        self.stream = stream or sys.stdout
        self.since = time.time()  # attempts begun before are not this sweep's
        self.started: dict[str, float] = {}
        self.finished: dict[str, str] = {}
        self.actual = self.estimated = 0.0  # of the trials finished in this sweep
        self.at_start: dict[str, float] = {}  # estimates of the queued trials, when queued

    def left(self, trial_id: str) -> float:
        """Estimated wall time still to a trial from how far its run got (`run_progress`: an
        adopted or interrupted run counts what it has done)."""
        t = self.trials[trial_id]
        run_dir = runner.find_run(runner.trial_folder(self.storage, t))
        return estimate_seconds(t, runner.run_progress(t, run_dir))

    def say(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def steps(self, trial_id: str) -> tuple[int, float | None]:
        """(env steps, steps/s) the trial's progress.json reports for this attempt; before
        its first write, the step the attempt started from (a complete run: its last)."""
        folder = runner.trial_folder(self.storage, self.trials[trial_id])
        record = runner.progress_of(folder)
        if record is None:
            attempts = read_jsonl(folder / runner.ATTEMPTS)
            return (int(attempts[-1]["start_step"]) if attempts else 0), None
        return int(record["step"]), float(record["steps_per_s"])

    def is_running(self, trial_id: str) -> bool:
        """Whether an attempt at the trial began in this sweep (its attempts.jsonl says so:
        true of a Ray task on another node as of a pool worker); notes when it was seen."""
        if trial_id not in self.started:
            folder = runner.trial_folder(self.storage, self.trials[trial_id])
            attempts = read_jsonl(folder / runner.ATTEMPTS)
            if not attempts or attempts[-1]["time"] < self.since:
                return False
            self.started[trial_id] = time.monotonic()
        return True

    def finish(self, trial_id: str, outcome: dict[str, Any]) -> None:
        t = self.trials[trial_id]
        status = outcome["status"]
        self.finished[trial_id] = status
        took = time.monotonic() - self.started.get(trial_id, time.monotonic())
        if status == "done":
            self.actual += took
            self.estimated += self.at_start.get(trial_id, estimate_seconds(t))
            result = runner.read_json(runner.trial_folder(self.storage, t) / runner.RESULT)
            e = (result or {}).get("evaluation", {})
            self.say(
                f"done     {_name(t)}  success {e.get('successes')}/{e.get('episodes')}  "
                f"collisions {e.get('collisions')}/{e.get('episodes')}  ({_duration(took)})"
            )
        elif status == "failed":
            self.say(f"failed   {_name(t)}  {outcome['reason']}")

    def calibration(self) -> float:
        """Measured over estimated time of this sweep's finished trials (1 before any)."""
        return self.actual / self.estimated if self.estimated > 0 else 1.0

    def report(self, running: list[str], queued: list[str]) -> None:
        """One line per running trial, then the total."""
        k = self.calibration()
        left = []
        for trial_id in running:
            t = self.trials[trial_id]
            step, rate = self.steps(trial_id)
            eta = estimate_seconds(t, step) * k
            if rate and step < t.total_steps:  # measured speed, estimated evaluation
                evaluation = estimate_seconds(t, t.total_steps) * k
                eta = (t.total_steps - step) / rate + evaluation
            left.append(eta)
            if not t.total_steps or step >= t.total_steps:  # no RL steps (left) to count
                what = (
                    "distilling, then evaluating" if isinstance(t, DistillTrial) else "evaluating"
                )
                self.say(f"running  {_name(t)}  {what}  ETA {_duration(eta)}")
                continue
            speed = "starting" if rate is None else f"{rate:.1f} steps/s"
            self.say(
                f"running  {_name(t)}  step {step}/{t.total_steps}  {speed}  ETA {_duration(eta)}"
            )
        left += [self.at_start.get(i, estimate_seconds(self.trials[i])) * k for i in queued]
        done = sum(s in ("done", "skipped") for s in self.finished.values())
        failed = sum(s == "failed" for s in self.finished.values())
        self.say(
            f"total    {done}/{len(self.trials)} done, {len(running)} running, "
            f"{len(queued)} queued, {failed} failed; ETA {_duration(makespan(left, self.workers))}"
        )


def dependencies(t: Planned, finished: dict[str, str], planned: set[str], storage: Path) -> str:
    """Whether `t` may start: ready (every trial it depends on is done), waiting (one is
    still to finish in this sweep), or why it never will (one failed, or is neither done
    nor among this sweep's `planned` ids)."""
    state = "ready"
    for d in t.depends:
        status = finished.get(d.trial_id)
        if status in ("done", "skipped"):
            continue
        if status == "failed":
            return f"its run {d.folder_name} failed"
        if d.trial_id not in planned:
            if runner.trial_state(runner.trial_folder(storage, d)) == "done":
                continue
            return f"its run {d.folder_name} is not done and not in this plan"
        state = "waiting"
    return state


def sweep(
    config: ReproduceConfig,
    trials: list[Planned],
    train_fn,
    eval_fn=None,
    backend=None,
    distill_fn=None,
) -> dict[str, str]:
    """Run every trial not done yet (on `backend`; default: Ray with ``ray``, else the
    process pool), each trial that depends on others once they are done; returns trial id
    -> final status."""
    storage = config.storage_path()
    workers = config.worker_count()
    progress = Progress(trials, storage, workers)
    pending, held = [], []  # held: until the trials it depends on are done
    restore = runs_to_restore(trials, storage)
    for t in trials:
        folder = runner.trial_folder(storage, t)
        if t.trial_id in restore:
            runner.mark_restore(folder, restore[t.trial_id])
            pending.append(t)
            progress.say(
                f"restore  {_name(t)}: done elsewhere, its run is needed by "
                f"{', '.join(restore[t.trial_id])}  est. {_duration(estimate_seconds(t))}"
            )
        elif runner.trial_state(folder) == "done":
            progress.finished[t.trial_id] = "skipped"
        else:
            (held if t.depends else pending).append(t)
            progress.at_start[t.trial_id] = progress.left(t.trial_id)
            progress.say(f"queued   {_name(t)}  est. {_duration(progress.at_start[t.trial_id])}")
    skipped = len(trials) - len(pending) - len(held)
    if skipped:
        progress.say(f"skipped  {skipped} trials done before (their result.json)")
    if not pending and not held:
        return progress.finished
    if backend is None:
        slots = min(workers, len(pending) + len(held))
        backend = RayBackend(config.ray) if config.ray else PoolBackend(slots)
    handles = {
        backend.submit(t, storage, train_fn, eval_fn, distill_fn): t.trial_id for t in pending
    }
    planned = set(progress.trials)
    last = 0.0
    try:
        while True:
            for t in list(held):
                state = dependencies(t, progress.finished, planned, storage)
                if state == "waiting":
                    continue
                held.remove(t)
                if state == "ready":
                    handles[backend.submit(t, storage, train_fn, eval_fn, distill_fn)] = t.trial_id
                else:
                    progress.finish(t.trial_id, runner.block_trial(t, storage, state))
            if not handles:
                for t in held:  # waits on a trial that waits too: nothing will free it
                    reason = "the trials it depends on cannot run in this sweep"
                    progress.finish(t.trial_id, runner.block_trial(t, storage, reason))
                break
            for handle, outcome in backend.wait(list(handles), timeout=2.0):
                trial_id = handles.pop(handle)
                if outcome["status"] == "busy":  # another sweep (or an orphan) has it: later
                    progress.say(f"busy     {_name(progress.trials[trial_id])}: retrying")
                    time.sleep(1.0)
                    again = backend.submit(
                        progress.trials[trial_id], storage, train_fn, eval_fn, distill_fn
                    )
                    handles[again] = trial_id
                    continue
                progress.finish(trial_id, outcome)
            running = [i for i in handles.values() if progress.is_running(i)]
            if time.monotonic() - last >= config.progress_every and handles:
                queued = [i for i in handles.values() if i not in running]
                progress.report(running, queued + [t.trial_id for t in held])
                last = time.monotonic()
    finally:
        backend.close()
    return progress.finished


def collect(trials: list[Planned], storage: Path) -> tuple[dict[str, Any], dict[str, str]]:
    """(results, failure reasons) by trial id, read from the trial folders."""
    results, failures = {}, {}
    for t in trials:
        folder = runner.trial_folder(storage, t)
        result = runner.read_json(folder / runner.RESULT)
        if result is not None:
            results[t.trial_id] = result
            continue
        failure = runner.read_json(folder / runner.FAILURE)
        if failure is not None:
            failures[t.trial_id] = failure["reason"]
    return results, failures


def partial_steps(trials: list[Planned], storage: Path) -> dict[str, int]:
    """Env steps trained so far (the step a restart resumes from) of each unfinished trial
    with a checkpoint: an interim report says how far a trial got, not just "not run"."""
    steps = {}
    for t in trials:
        folder = runner.trial_folder(storage, t)
        if runner.trial_state(folder) != "partial":
            continue
        trained = runner.trained_steps(runner.find_run(folder))
        if trained > 0:
            steps[t.trial_id] = trained
    return steps


def run(config: ReproduceConfig, train_fn, eval_fn=None, backend=None, distill_fn=None) -> int:
    """The command: plan, (dry run or) sweep, report. Exit status 1 when a trial failed.
    `eval_fn` and `distill_fn` replace the held-out evaluation and `cfrs distill` (tests)."""
    if config.cell == "cluttered":
        from cfrs.sweeps.clutter_report import write_report
    else:
        from cfrs.sweeps.reproduce_report import write_report

    trials = selected_plan(config)
    storage = config.storage_path()
    workers = config.worker_count()
    adoptable: set[str] = set()
    if config.adopt:
        from cfrs.sweeps.adopt import adopt

        # an evaluation trains no run; a student is a distill run
        trained = [t for t in trials if isinstance(t, (Trial, DistillTrial))]
        lines, adoptable = adopt(trained, storage, config.adopt, dry_run=config.dry_run)
        print("\n".join(lines))
    if config.dry_run:
        print("\n".join(dry_run_lines(trials, storage, workers, frozenset(adoptable))))
        return 0
    started = time.monotonic()
    names = {t.folder_name for t in trials}
    others = [p for p in storage.glob("*__*__*__*") if p.is_dir() and p.name not in names]
    if others:
        print(f"note     {len(others)} trial folders in {storage} are not in this plan "
              "(another scale, filter or config); left untouched")  # fmt: skip
    # The folder's plan and report are the whole sweep's: a filter chooses what this
    # invocation runs, not what the report of the folder covers (a filtered run once left a
    # report of its two trials in place of the sweep's).
    whole = selected_plan(dataclasses.replace(config, labels=(), arms=(), seeds=()))
    plan_record = [
        {**t.describe(), "folder": t.folder_name, "estimate_s": estimate_seconds(t)} for t in whole
    ]
    atomic_write_text(config.out / "plan.json", json.dumps(plan_record, indent=1) + "\n")
    if not config.report_only:
        sweep(config, trials, train_fn, eval_fn, backend, distill_fn)
    results, failures = collect(whole, storage)
    # A report regenerated from stored trials timed nothing; say nothing rather than "0 s".
    elapsed_s = None if config.report_only else time.monotonic() - started
    partial = partial_steps(whole, storage)
    path = write_report(config.out, whole, results, failures, elapsed_s, partial)
    print(f"wrote {path} ({len(results)}/{len(whole)} trials done, {len(failures)} failed)")
    ran = {t.trial_id for t in trials}
    return 1 if ran & failures.keys() else 0  # a failure of this invocation's trials


def main(config: ReproduceConfig, train_fn) -> int:
    """`cfrs reproduce` (`train_fn`: the training loop, passed in by the CLI)."""
    return run(config, train_fn)
