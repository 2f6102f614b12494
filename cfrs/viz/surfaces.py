"""`cfrs surfaces`: control surfaces of every phase's two layers (the paper's Figs. 5-7),
the membership functions, and the cascade's phase weights, as PNG files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cfrs.atomic import atomic_savefig
from cfrs.configuration import ConfigError
from cfrs.fuzzy import PHASES, CascadedSystem, FuzzySystem, evaluate, load, load_phase

PHASE_TITLES = {
    "start": "start phase (Table 2)",
    "avoid": "obstacle-avoidance phase (Table 3)",
    "align": "alignment and placement phase (Table 4)",
}


@dataclass(frozen=True)
class SurfacesConfig:
    """Render control surfaces and membership functions to PNG files."""

    out: Path = Path("runs/surfaces")
    """Folder for the PNG files (created if missing)."""
    forms: tuple[str, ...] = ("centroid", "weighted")
    """Inference forms to draw: centroid (the paper's) and/or weighted (Eq. 7)."""
    resolution: int = 61
    """Grid points per axis of each surface."""
    rules: Path | None = None
    """Draw this rule-base TOML file instead of the paper's three phases."""
    dpi: int = 110
    """Image resolution."""


def _figure_backend():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def layer_grid(system: FuzzySystem, layer_index: int, resolution: int, form: str):
    """(X, Y, Z) of one layer alone: columns on X, rows on Y, the layer's output on Z."""
    layer = system.layers[layer_index]
    sub = FuzzySystem(
        f"{system.name}:{layer.name}",
        {n: system.variables[n] for n in (layer.rows, layer.columns, layer.output)},
        (layer,),
    )
    g = np.linspace(0.0, 1.0, resolution)
    x, y = np.meshgrid(g, g)
    z = evaluate(sub, {layer.columns: x, layer.rows: y}, form).output
    return x, y, z


def draw_system(system: FuzzySystem, form: str, title: str, path: Path, config: SurfacesConfig):
    plt = _figure_backend()
    fig = plt.figure(figsize=(11, 4.8))
    for i, layer in enumerate(system.layers):
        ax = fig.add_subplot(1, len(system.layers), i + 1, projection="3d")
        x, y, z = layer_grid(system, i, config.resolution, form)
        ax.plot_surface(x, y, z, cmap="viridis", vmin=0, vmax=1, linewidth=0, antialiased=True)
        ax.set_xlabel(layer.columns)
        ax.set_ylabel(layer.rows)
        ax.set_zlabel(layer.output)
        ax.set_zlim(0, 1)
        ax.set_title(f"layer {i + 1}: {layer.columns} x {layer.rows} -> {layer.output}")
        ax.view_init(elev=28, azim=45 if i == 0 else 135)
    fig.suptitle(f"{title}, {form} form")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=config.dpi)
    plt.close(fig)


def draw_memberships(system: FuzzySystem, path: Path, config: SurfacesConfig):
    plt = _figure_backend()
    names = list(system.variables)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 2.8), sharey=True)
    x = np.linspace(0.0, 1.0, 401)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        var = system.variables[name]
        mu = var.partition.memberships(x)
        for i, label in enumerate(var.labels):
            ax.plot(x, mu[:, var.set_of_label(i)], label=label)
        ax.set_title(f"{name} ({var.polarity})")
        ax.set_xlabel(name)
    np.atleast_1d(axes)[0].set_ylabel("membership")
    np.atleast_1d(axes)[-1].legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=config.dpi)
    plt.close(fig)


def draw_schedule(cascade: CascadedSystem, path: Path, config: SurfacesConfig):
    plt = _figure_backend()
    sched = cascade.schedule
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2), sharey=True)
    sweeps = {
        "progress": (np.linspace(0, 1, 400), {"goal_distance": 1.0, "safety": 0.0}),
        "goal_distance": (np.linspace(0, 0.3, 400), {"progress": 0.8, "safety": 0.0}),
        "safety": (np.linspace(0, 1, 400), {"progress": 0.8, "goal_distance": 1.0}),
    }
    for ax, (signal, (values, fixed)) in zip(axes, sweeps.items(), strict=True):
        w = sched.weights(**{signal: values, **fixed})
        for k, phase in enumerate(PHASES):
            ax.plot(values, w[:, k], label=phase)
        ax.set_xlabel(signal + (" (r_aff)" if signal == "safety" else ""))
        ax.set_title(", ".join(f"{k}={v}" for k, v in fixed.items()), fontsize=9)
    axes[0].set_ylabel("phase weight")
    axes[-1].legend()
    fig.suptitle("cascade phase weights (smooth switching)")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=config.dpi)
    plt.close(fig)


def run(config: SurfacesConfig) -> list[Path]:
    for form in config.forms:
        if form not in ("centroid", "weighted", "centroid_discrete"):
            raise ConfigError(f"forms: unknown inference form {form!r}")
    if config.resolution < 2:
        raise ConfigError(f"resolution must be at least 2, got {config.resolution}")
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if config.rules is not None:
        systems = {load(config.rules).name: load(config.rules)}
    else:
        systems = {p: load_phase(p) for p in PHASES}
    for name, system in systems.items():
        for form in config.forms:
            path = out / f"surface_{name}_{form}.png"
            draw_system(system, form, PHASE_TITLES.get(name, name), path, config)
            written.append(path)
    first = next(iter(systems.values()))
    draw_memberships(first, out / "membership_functions.png", config)
    written.append(out / "membership_functions.png")
    if config.rules is None:
        draw_schedule(CascadedSystem.paper(), out / "cascade_weights.png", config)
        written.append(out / "cascade_weights.png")
    return written
