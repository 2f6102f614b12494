"""`cfrs`: one command with subcommands, each taking one config dataclass."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cfrs.configuration import UsageError, add_arguments, build, given_fields


def _surfaces(args: argparse.Namespace) -> int:
    from cfrs.viz import surfaces

    config = build(surfaces.SurfacesConfig, args)
    for path in surfaces.run(config):
        print(path)
    return 0


def _fuzzy_eval(args: argparse.Namespace) -> int:
    from cfrs.viz import fuzzy_csv

    config = build(fuzzy_csv.FuzzyEvalConfig, args)
    result = fuzzy_csv.run(config)
    print(f"wrote {result.rows} rows to {config.output}")
    if result.replaced:
        names = ", ".join(result.replaced)
        print(f"note: the input column(s) {names} were overwritten with the computed values")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from cfrs.evaluation import evaluate

    config = build(evaluate.EvalConfig, args)
    return evaluate.main(config)


def _render(args: argparse.Namespace) -> int:
    from cfrs.viz import render

    config = build(render.RenderConfig, args)
    return render.main(config)


def _scene(args: argparse.Namespace) -> int:
    from cfrs.viz import scene

    return scene.main(build(scene.SceneConfig, args))


def _train(args: argparse.Namespace) -> int:
    from cfrs.saved_runs.train_config import TrainConfig
    from cfrs.training import train

    config = build(TrainConfig, args)
    return train.main(config, given=given_fields(TrainConfig, args))


def _distill(args: argparse.Namespace) -> int:
    from cfrs.distillation import distill
    from cfrs.saved_runs.distill_config import DistillConfig

    config = build(DistillConfig, args)
    return distill.main(config, given=given_fields(DistillConfig, args))


def _protocol(args: argparse.Namespace) -> int:
    from cfrs.evaluation import protocol

    config = build(protocol.ProtocolConfig, args)
    return protocol.main(config)


def _reproduce(args: argparse.Namespace) -> int:
    from cfrs.sweeps import reproduce
    from cfrs.training import train

    config = build(reproduce.ReproduceConfig, args)
    return reproduce.main(config, train.train)  # the CLI wires the training loop in


def _export(args: argparse.Namespace) -> int:
    from cfrs.deploy import export

    return export.export_main(build(export.ExportConfig, args))


def _replay(args: argparse.Namespace) -> int:
    from cfrs.deploy import replay, trajectory

    positional = vars(args).pop("trajectory", None)
    if positional is not None:
        if getattr(args, "file", positional) != positional:
            message = f"two trajectory files: {positional} and --file {args.file}"
            raise trajectory.TrajectoryError(message)
        args.file = positional
    return replay.replay_main(build(replay.ReplayConfig, args))


def _commands() -> dict[str, tuple[str, type, Callable[[argparse.Namespace], int]]]:
    # The config modules import neither MuJoCo nor torch at module level: --help stays fast.
    from cfrs.deploy.export import ExportConfig
    from cfrs.deploy.replay import ReplayConfig
    from cfrs.evaluation.evaluate import EvalConfig
    from cfrs.evaluation.protocol import ProtocolConfig
    from cfrs.saved_runs.distill_config import DistillConfig
    from cfrs.saved_runs.train_config import TrainConfig
    from cfrs.sweeps.reproduce import ReproduceConfig
    from cfrs.viz.fuzzy_csv import FuzzyEvalConfig
    from cfrs.viz.render import RenderConfig
    from cfrs.viz.scene import SceneConfig
    from cfrs.viz.surfaces import SurfacesConfig

    return {
        "train": (
            "train a DDPG/TD3/SAC agent on a cell env (checkpoints, --resume, eval)",
            TrainConfig,
            _train,
        ),
        "distill": (
            "distil a state teacher (a train run, or the route follower) into an RGB-D "
            "student by DAgger (checkpoints, --resume, eval)",
            DistillConfig,
            _distill,
        ),
        "eval": (
            "run episodes of a policy or a trained run; success/collision rates as JSON",
            EvalConfig,
            _eval,
        ),
        "protocol": (
            "tabulate BS1-3 / ETE0-3 evaluations as the paper's Figure 9 and Table 6",
            ProtocolConfig,
            _protocol,
        ),
        "reproduce": (
            "the paper's Section 5 by one command: plan, train what is missing (in parallel, "
            "or on Ray), evaluate, report Fig. 9, Table 6, Figs. 10-11",
            ReproduceConfig,
            _reproduce,
        ),
        "render": (
            "write the cameras' RGB and depth images and a video of a seeded scene",
            RenderConfig,
            _render,
        ),
        "scene": (
            "write a seeded layout (spool, C, start, every obstacle) as a scene file for --scene",
            SceneConfig,
            _scene,
        ),
        "surfaces": (
            "render control surfaces and membership functions (Figs. 5-7)",
            SurfacesConfig,
            _surfaces,
        ),
        "fuzzy eval": ("evaluate a rule base on a CSV of cost terms", FuzzyEvalConfig, _fuzzy_eval),
        "export": (
            "record one episode as a trajectory file: CSV, JSON or a URScript program",
            ExportConfig,
            _export,
        ),
        "replay": (
            "replay a trajectory file in the simulator; success and TCP deviation",
            ReplayConfig,
            _replay,
        ),
    }


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cfrs",
        description="Cascaded fuzzy reward systems for deep-RL path planning (Zhao et al. 2024).",
        allow_abbrev=False,  # --total is not --total-steps: a typo must not pick a flag
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, Any] = {}
    for name, (help_text, cls, func) in _commands().items():
        words = name.split()
        target = sub
        if len(words) == 2:
            if words[0] not in groups:
                group = sub.add_parser(words[0], help=f"{words[0]} tools", allow_abbrev=False)
                groups[words[0]] = group.add_subparsers(
                    dest="subcommand", required=True, metavar="SUBCOMMAND"
                )
            target = groups[words[0]]
        p = target.add_parser(
            words[-1], help=help_text, description=cls.__doc__, allow_abbrev=False
        )
        add_arguments(p, cls)
        if name == "replay":  # cfrs replay FILE (or --file FILE)
            p.add_argument("trajectory", nargs="?", type=Path, metavar="FILE", help="= --file")
        p.set_defaults(func=func)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    func = args.func
    del args.func, args.command
    if hasattr(args, "subcommand"):
        del args.subcommand
    try:
        return func(args)
    except Exception as exc:
        if not isinstance(exc, user_errors()):
            raise  # a bug: keep its traceback
        print(f"cfrs: error: {exc}", file=sys.stderr)
        return 2


def user_errors() -> tuple[type[Exception], ...]:
    """The project's error types for input a user can fix, reported in one line:
    `UsageError` (config values and files, `ConfigError`, `CheckpointError`), a rule-base
    file's `RuleBaseError`, a phase-route file's `PhaseGoalError` and a scene file's
    `SceneError`. Every other exception
    is a bug and keeps its traceback."""
    from cfrs.fuzzy import RuleBaseError

    types: list[type[Exception]] = [UsageError, RuleBaseError]
    phase_goals = sys.modules.get("cfrs.envs.phase_goals")  # not imported: not raised
    if phase_goals is not None:
        types.append(phase_goals.PhaseGoalError)
    scene_file = sys.modules.get("cfrs.envs.scene_file")
    if scene_file is not None:
        types.append(scene_file.SceneError)
    return tuple(types)


if __name__ == "__main__":
    sys.exit(main())
