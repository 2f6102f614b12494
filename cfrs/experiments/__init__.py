"""Deprecated: the old flat home of the commands, kept for one release.

Its modules now live in wings, one per question (see the README's "What is here"):
`cfrs.saved_runs`, `cfrs.policies`, `cfrs.evaluation`, `cfrs.training`, `cfrs.distillation`,
`cfrs.sweeps`, `cfrs.deploy` and `cfrs.viz`. ``import cfrs.experiments.models`` (and every
other old module name) still works: it warns with a DeprecationWarning and gives a module
that reads its names from the new homes listed in `MOVED`, first match first. Nothing in
cfrs imports this package.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings
from typing import Any

MOVED: dict[str, tuple[str, ...]] = {
    "adopt": ("cfrs.sweeps.adopt",),
    "callbacks": ("cfrs.training.callbacks",),
    "distill": ("cfrs.distillation.distill", "cfrs.saved_runs.students"),
    "distill_config": ("cfrs.saved_runs.distill_config",),
    "evaluate": (
        "cfrs.evaluation.evaluate",
        "cfrs.policies.builtin",
        "cfrs.policies.trained",
        "cfrs.saved_runs.envs",
    ),
    "fuzzy_csv": ("cfrs.viz.fuzzy_csv",),
    "learning_curve": ("cfrs.training.learning_curve",),
    "models": ("cfrs.saved_runs.models", "cfrs.policies.trained"),
    "protocol": ("cfrs.evaluation.protocol",),
    "render": ("cfrs.viz.render",),
    "reproduce": ("cfrs.sweeps.reproduce",),
    "reproduce_report": ("cfrs.sweeps.reproduce_report",),
    "run_folder": ("cfrs.saved_runs.folder",),
    "scene": ("cfrs.viz.scene",),
    "stats": ("cfrs.evaluation.stats",),
    "surfaces": ("cfrs.viz.surfaces",),
    "train": ("cfrs.training.train",),
    "train_config": ("cfrs.saved_runs.train_config",),
    "train_envs": ("cfrs.saved_runs.envs",),
    "trajectory": ("cfrs.deploy.trajectory", "cfrs.deploy.export", "cfrs.deploy.replay"),
    "trial_runner": ("cfrs.sweeps.trial_runner",),
    "trials": ("cfrs.sweeps.trials",),
    "urscript": ("cfrs.deploy.urscript",),
}
"""Old module name in cfrs.experiments -> the modules that now hold its names."""


def _old_module(name: str) -> types.ModuleType:
    """A stand-in for ``cfrs.experiments.<name>`` whose attributes come from its new homes."""
    homes = MOVED[name]
    warnings.warn(
        f"cfrs.experiments.{name} moved to {' and '.join(homes)}; the old path goes away in "
        "the next release",
        DeprecationWarning,
        stacklevel=3,
    )
    modules = [importlib.import_module(home) for home in homes]
    module = types.ModuleType(f"{__name__}.{name}", modules[0].__doc__)

    def __getattr__(attr: str) -> Any:
        for home in modules:
            if hasattr(home, attr):
                return getattr(home, attr)
        raise AttributeError(f"module {module.__name__!r} has no attribute {attr!r}")

    module.__getattr__ = __getattr__  # type: ignore[method-assign]
    module.__all__ = [n for m in modules for n in getattr(m, "__all__", ())]
    return module


class _OldPaths(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds ``cfrs.experiments.<old name>`` (so ``import`` and ``from ... import`` work)."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None):
        package, _, name = fullname.rpartition(".")
        if package == __name__ and name in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec) -> types.ModuleType:
        return _old_module(spec.name.rpartition(".")[2])

    def exec_module(self, module: types.ModuleType) -> None:
        pass


if not any(isinstance(finder, _OldPaths) for finder in sys.meta_path):
    sys.meta_path.append(_OldPaths())


def __getattr__(name: str) -> Any:
    """``cfrs.experiments.evaluate`` as an attribute, e.g. after ``import cfrs.experiments``."""
    if name in MOVED:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
