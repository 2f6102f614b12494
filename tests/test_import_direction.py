"""Import rules of cfrs, read from the source (imports inside functions count).

The packages form layers, each importing only the layers below it (`LAYERS`, the README's
"What is here" table): a wing never reaches up into a wing that uses it, so evaluation can
be read without training or distillation. No module imports itself round a circle, and only
the CLI imports the training loop. The checker is tried on synthetic bad imports, so a
broken checker cannot pass silently.
"""

import ast
from pathlib import Path

import pytest

import cfrs

PACKAGE = Path(cfrs.__file__).parent
TRAIN = "cfrs.training.train"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("cfrs", "cfrs.atomic", "cfrs.configuration"),
    ("cfrs.fuzzy",),
    ("cfrs.rewards",),
    ("cfrs.envs",),
    ("cfrs.agents", "cfrs.planning"),
    ("cfrs.viz",),
    ("cfrs.saved_runs",),
    ("cfrs.policies",),
    ("cfrs.evaluation",),
    ("cfrs.training", "cfrs.distillation"),
    ("cfrs.sweeps", "cfrs.deploy"),
    ("cfrs.cli",),
)
"""Lowest first. A module may import its own package and the layers below its package's;
packages of one layer do not import one another."""

DEPRECATED = "cfrs.experiments"
"""The old flat package: a shim that imports nothing by name (`cfrs.experiments.MOVED`)."""


def _module(path: Path, root: Path = PACKAGE) -> str:
    """The dotted name of the module at `path` in the package at `root`."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, root: Path = PACKAGE) -> set[str]:
    """The modules `path` imports: ``import a.b`` gives a.b; ``from a import b`` gives a and
    a.b (b may be a module); relative imports are resolved against the file's package."""
    return _imports_of(path.read_text(encoding="utf-8"), path, root)


def _imports_of(source: str, path: Path, root: Path = PACKAGE) -> set[str]:
    name = _module(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source, str(path))):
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


def _package(module: str) -> str | None:
    """The entry of `LAYERS` that `module` belongs to (the longest that prefixes it)."""
    owners = [
        p
        for layer in LAYERS
        for p in layer
        if module == p or (p != "cfrs" and module.startswith(p + "."))
    ]
    return max(owners, key=len) if owners else None


def _rank(package: str) -> int:
    return next(k for k, layer in enumerate(LAYERS) if package in layer)


def wrong_way(module: str, imported: set[str]) -> list[str]:
    """The imports of `module` that break the layers, as 'module -> imported' lines."""
    mine = _package(module)
    bad = []
    for other in sorted(imported):
        theirs = _package(other) if other.startswith("cfrs") else None
        if theirs is None or theirs in (mine, "cfrs") or other.startswith(DEPRECATED):
            if other.startswith(DEPRECATED) and not module.startswith(DEPRECATED):
                bad.append(f"{module} -> {other} (deprecated)")
            continue
        if mine is None or _rank(theirs) >= _rank(mine):
            bad.append(f"{module} -> {other}")
    return bad


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of cfrs it imports. A package's __init__ importing its own
    submodules is its face (re-exports), not an arrow: importing a submodule runs the
    __init__ first anyway, so a submodule may read its package's constants."""
    modules = {_module(p): p for p in _files()}
    graph = {}
    for module, path in modules.items():
        own = module + "." if path.name == "__init__.py" else None
        found = _imports(path) & modules.keys() - {module}
        graph[module] = {m for m in found if own is None or not m.startswith(own)}
    return graph


def circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of `graph` as a path that ends where it starts (None: no circle)."""
    state: dict[str, str] = {}

    def visit(module: str, path: list[str]) -> list[str] | None:
        state[module] = "open"
        for other in sorted(graph.get(module, ())):
            if state.get(other) == "open":
                return [*path, module, other]
            if other not in state and (found := visit(other, [*path, module])):
                return found
        state[module] = "done"
        return None

    for module in sorted(graph):
        if module not in state and (found := visit(module, [])):
            return found
    return None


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


def test_every_package_has_its_layer():
    packages = {_module(p) for p in _files() if p.name == "__init__.py"} - {DEPRECATED}
    modules = {_module(p) for p in PACKAGE.glob("*.py")}
    unplaced = sorted(m for m in packages | modules if _package(m) is None)
    assert not unplaced, f"add these to LAYERS: {unplaced}"


def test_no_import_goes_the_wrong_way():
    bad = [line for p in _files() for line in wrong_way(_module(p), _imports(p))]
    assert not bad, "imports against the layers (LAYERS):\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("module", "code"),
    [
        ("cfrs.evaluation.evaluate", "from cfrs.training.train import train"),
        ("cfrs.evaluation.evaluate", "def f():\n    from cfrs.distillation import distill"),
        ("cfrs.policies.trained", "import cfrs.evaluation.stats"),
        ("cfrs.envs.cell_env", "from cfrs.agents import make_agent"),
        ("cfrs.training.train", "from cfrs.distillation.distill import distill"),
        ("cfrs.fuzzy.system", "from cfrs.cli import main"),
        ("cfrs.sweeps.trials", "from cfrs.experiments.trials import plan"),
    ],
)
def test_the_checker_sees_a_wrong_way_import(module, code):
    path = PACKAGE / Path(*module.split(".")).with_suffix(".py")
    assert wrong_way(module, _imports_of(code, path)), code


def test_the_checker_lets_the_right_way_pass():
    path = PACKAGE / "training" / "train.py"
    code = "from cfrs.evaluation import evaluate\nfrom cfrs.training.callbacks import X\n"
    assert wrong_way("cfrs.training.train", _imports_of(code, path)) == []


def test_no_module_imports_itself_round_a_circle():
    assert circle(import_graph()) is None, " -> ".join(circle(import_graph()))


def test_the_circle_finder_finds_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circle(graph) == ["a", "b", "c", "a"]
    assert circle({"a": {"b"}, "b": set()}) is None


def test_only_the_cli_imports_the_training_loop():
    importers = {
        path.relative_to(PACKAGE.parent).as_posix()
        for path in _files()
        if TRAIN in _imports(path) and _module(path) != TRAIN
    }
    assert importers == {"cfrs/cli.py"}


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
