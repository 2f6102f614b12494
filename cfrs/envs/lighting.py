"""Lighting changes of the cell: a robustness test of policies that read RGB images.

A work cell's light is never the one a policy was trained under: lamps age, a door opens,
the sun moves across a skylight. `varied_lighting` draws such a change from the cell's
nominal lights (`Lighting`); `Simulation.set_lighting` applies it. Depth is unchanged: a
Kinect's depth comes from its own infrared pattern, not from the room's light.

Pure NumPy, like ``cameras.py``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["MAX_LIGHTING", "Lighting", "checked_strength", "varied_lighting"]

MAX_LIGHTING = 0.9
"""Largest strength: at 1 a light could go out altogether, which is a blind test, not a
lighting one (`blank_cameras` is that test)."""
TURN_DEG = 90.0
"""At strength 1 a directional light turns by up to this much about the vertical."""
TINT = 1.0 / 3.0
"""At strength 1 a light's colour shifts by up to this fraction warmer or colder."""


class Lighting(NamedTuple):
    """The cell's lights as MuJoCo's model holds them."""

    diffuse: np.ndarray
    """(n, 3) each light's diffuse colour."""
    direction: np.ndarray
    """(n, 3) each light's direction (unit, in its body's frame: the world's here)."""
    headlight_ambient: np.ndarray
    """(3,) the headlight's ambient colour (lights every surface evenly)."""
    headlight_diffuse: np.ndarray
    """(3,) the headlight's diffuse colour (shines along the camera's view)."""


def checked_strength(strength: Any) -> float:
    """``strength`` as a float in [0, MAX_LIGHTING], or a ValueError that names it."""
    if isinstance(strength, bool) or not isinstance(strength, int | float | np.number):
        raise ValueError(f"lighting must be a number in [0, {MAX_LIGHTING:g}], got {strength!r}")
    strength = float(strength)
    if not 0.0 <= strength <= MAX_LIGHTING:  # also refuses NaN
        raise ValueError(f"lighting must be in [0, {MAX_LIGHTING:g}], got {strength!r}")
    return strength


def varied_lighting(rng: np.random.Generator, nominal: Lighting, strength: float) -> Lighting:
    """The nominal lighting as changed by ``strength`` in [0, MAX_LIGHTING].

    Each light (the headlight's ambient and diffuse parts counted as two) gets its own draw:
    its brightness is scaled by a uniform factor in [1 - strength, 1 + strength], and its
    colour is tinted warmer or colder by up to strength / 3 (red up and blue down, or the
    reverse); each directional light turns about the vertical by up to 90 * strength
    degrees, keeping its elevation. Colours are clipped to [0, 1], as MuJoCo's are. At
    strength 0 nothing is drawn and the nominal lighting comes back unchanged.
    """
    strength = checked_strength(strength)
    if strength == 0.0:
        return Lighting(*(np.array(part, dtype=float) for part in nominal))
    colours = np.vstack(
        [nominal.diffuse, nominal.headlight_ambient[None], nominal.headlight_diffuse[None]]
    )
    n = len(colours)
    brightness = rng.uniform(1.0 - strength, 1.0 + strength, n)
    tint = rng.uniform(-TINT * strength, TINT * strength, n)
    shift = np.stack([1.0 + tint, np.ones(n), 1.0 - tint], axis=1)
    colours = np.clip(colours * brightness[:, None] * shift, 0.0, 1.0)
    turns = np.radians(rng.uniform(-TURN_DEG * strength, TURN_DEG * strength, len(nominal.diffuse)))
    direction = np.array(nominal.direction, dtype=float)
    cos, sin = np.cos(turns), np.sin(turns)
    x, y = direction[:, 0].copy(), direction[:, 1].copy()
    direction[:, 0], direction[:, 1] = cos * x - sin * y, sin * x + cos * y
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    lights = len(nominal.diffuse)
    return Lighting(colours[:lights], direction, colours[lights], colours[lights + 1])
