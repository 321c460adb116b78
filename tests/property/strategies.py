"""Hypothesis strategies shared by the property tests: surfaces, chart points, rotations."""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
from hypothesis import reject
from hypothesis import strategies as st

from wbqp.model.rotations import exp3
from wbqp.model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid, Surface

# Object sizes (m): a 1 cm radius (curvature 100 /m) keeps central differences with h = 1e-6
# accurate to ~1e-7 of the derivative; flats may vanish (a circle, a sphere-like box).
SIZE = st.floats(0.01, 0.2)
FLAT = st.one_of(st.just(0.0), st.floats(0.0, 0.1))

rounded_rectangles = st.builds(RoundedRectangle, FLAT, FLAT, SIZE, SIZE)
spheres = st.builds(Sphere, SIZE)
spheroids = st.builds(Spheroid, SIZE, SIZE)
cylinders = st.builds(Cylinder, SIZE, SIZE)
# latitude limits between the atlas' 35.26 deg (plus a margin) and 85 deg
rounded_boxes = st.builds(
    RoundedBox,
    FLAT,
    FLAT,
    FLAT,
    SIZE,
    axis=st.sampled_from("xyz"),
    latitude_limit=st.floats(math.radians(40.0), math.radians(85.0)),
)

SURFACES = {
    "rounded_rectangle": rounded_rectangles,
    "sphere": spheres,
    "spheroid": spheroids,
    "cylinder": cylinders,
    "rounded_box": rounded_boxes,
}
surfaces = st.one_of(*SURFACES.values())


def breaks(surface: Surface) -> tuple[list[float], list[float]]:
    """Where the chart's second derivatives jump: ``(u values, v values)`` (C1 surfaces)."""
    if isinstance(surface, RoundedRectangle):
        return [*surface._start_list, surface.perimeter], []
    if isinstance(surface, RoundedBox):
        h = surface._half_height
        return [*surface._section._start_list, surface.perimeter], [-h, h]
    return [], []


@st.composite
def chart_points(draw, surface: Surface, margin: float = 0.0, smooth: float = 0.0):
    """``xi`` inside the chart domain: ``margin`` from the ends of a non-periodic axis, and
    ``smooth`` from every break of the second derivatives (none when 0)."""
    xi = []
    for axis in surface.axes:
        if axis.periodic:
            # any multiple of the period away: wrap() brings it back
            turns = draw(st.integers(-2, 2))
            value = draw(st.floats(axis.lower, axis.upper, exclude_max=True))
            xi.append(value + turns * axis.period)
        else:
            xi.append(draw(st.floats(axis.lower + margin, axis.upper - margin)))
    if smooth > 0.0:
        u_breaks, v_breaks = breaks(surface)
        u = surface.wrap(np.array(xi))[0]
        if any(abs(u - b) < smooth for b in u_breaks) or any(
            abs(xi[1] - b) < smooth for b in v_breaks
        ):
            reject()
    return np.array(xi)


rotation_vectors = st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3).map(np.array)
rotations = rotation_vectors.map(exp3)
"""Rotation matrices ``exp(S(w))``, ``|w_k| <= pi`` (every rotation is reached)."""

positions = st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3).map(np.array)


def same(a: Any, b: Any) -> bool:
    """Equal values of the same types, floats to the bit (so -0.0 is not 0.0, NaN is NaN)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    return bool(a == b)
