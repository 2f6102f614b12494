"""Import rules of `cfrs.experiments`, read from the source (imports inside functions count):
only the CLI imports the training loop, and the experiments modules import one another one
way, so no circle (such as train <-> evaluate) can come back."""

import ast
from pathlib import Path

import cfrs

PACKAGE = Path(cfrs.__file__).parent
TRAIN = "cfrs.training.train"


def _module(path: Path, root: Path = PACKAGE) -> str:
    """The dotted name of the module at `path` in the package at `root`."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, root: Path = PACKAGE) -> set[str]:
    """The modules `path` imports: ``import a.b`` gives a.b; ``from a import b`` gives a and
    a.b (b may be a module); relative imports are resolved against the file's package."""
    name = _module(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    return found


def _files() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_the_resolver_reads_the_forms_of_import(tmp_path):
    folder = tmp_path / "cfrs" / "training"
    folder.mkdir(parents=True)
    source = folder / "probe.py"
    forms = {
        "import cfrs.training.train": TRAIN,
        "from cfrs.training import train": TRAIN,
        "from cfrs.training.train import main": TRAIN,
        "from . import train": TRAIN,
        "from .train import main": TRAIN,
        "from .. import cli": "cfrs.cli",
        "def f():\n    from cfrs.training import train as T": TRAIN,
    }
    for code, expected in forms.items():
        source.write_text(code + "\n")
        assert expected in _imports(source, root=tmp_path / "cfrs"), code


def test_only_the_cli_imports_the_training_loop():
    importers = {
        path.relative_to(PACKAGE.parent).as_posix()
        for path in _files()
        if TRAIN in _imports(path) and _module(path) != TRAIN
    }
    assert importers == {"cfrs/cli.py"}


def test_experiments_modules_import_one_another_one_way():
    wings = ("saved_runs", "policies", "evaluation", "training", "distillation", "sweeps")
    wings += ("deploy", "viz")
    modules = {_module(p): p for w in wings for p in (PACKAGE / w).glob("*.py")}
    edges = {m: sorted(_imports(p) & modules.keys() - {m}) for m, p in modules.items()}
    state: dict[str, str] = {}

    def visit(module: str, path: list[str]) -> None:
        state[module] = "open"
        for other in edges[module]:
            assert state.get(other) != "open", " -> ".join([*path, module, other])
            if other not in state:
                visit(other, [*path, module])
        state[module] = "done"

    for module in sorted(modules):
        if module not in state:
            visit(module, [])


def test_ray_is_imported_only_where_it_is_asked_for():
    """Ray is an optional extra (cfrs[ray]): no module may import it at module level."""
    for path in _files():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
        names = {a.name for n in top for a in n.names} | {
            n.module for n in top if isinstance(n, ast.ImportFrom) and n.module
        }
        assert not any(name == "ray" or name.startswith("ray.") for name in names), path


def test_the_reproduce_plan_needs_no_learner():
    """`cfrs reproduce --dry-run` plans without torch, JAX or MuJoCo (instant)."""
    import subprocess
    import sys

    code = (
        "import sys; from pathlib import Path; from cfrs.sweeps import reproduce as R; "
        "R.dry_run_lines(R.plan('paper', Path('configs')), Path('/nonexistent'), 2); "
        "print(sorted(m for m in ('torch', 'jax', 'mujoco', 'ray') if m in sys.modules))"
    )
    root = PACKAGE.parent
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert out.stdout.strip() == "[]", out.stderr


def test_the_old_experiments_paths_warn_and_resolve():
    """`cfrs.experiments.*` (the README's old examples) works for one release, with a warning."""
    import importlib
    import sys
    import warnings

    import pytest

    from cfrs.saved_runs.models import load_model

    for name in [m for m in sys.modules if m.startswith("cfrs.experiments.")]:
        del sys.modules[name]
    with pytest.warns(DeprecationWarning, match="cfrs.saved_runs.models"):
        old = importlib.import_module("cfrs.experiments.models")
    assert old.load_model is load_model
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same old module again: no second warning
        from cfrs.experiments.models import load_model as again
    assert again is load_model
    with pytest.warns(DeprecationWarning, match="cfrs.evaluation.evaluate"):
        from cfrs.experiments import evaluate
    from cfrs.evaluation.evaluate import EvalConfig

    assert evaluate.EvalConfig is EvalConfig
