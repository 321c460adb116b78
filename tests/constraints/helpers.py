"""Helpers of the constraint tests: states and finite differences."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from wbqp.model.grasp import Grasp
from wbqp.model.state import SystemState

STEP = 1e-6


def make_state(grasp: Grasp, q: np.ndarray, R_o=None, p_o=None, dl: float = 2e-5) -> SystemState:
    """A state whose contact variables come from the geometry (as tests/model/test_grasp.py)."""
    R_o = np.eye(3) if R_o is None else R_o
    p_o = np.zeros(3) if p_o is None else p_o
    eta = grasp.initial_eta(q, R_o, p_o)
    return SystemState.create(q, eta, np.full(len(grasp.contacts), dl), R_o, p_o)


def random_states(
    grasp: Grasp, state: SystemState, count: int = 3, seed: int = 0, scale: float = 0.05
) -> Iterator[SystemState]:
    """States with q~ perturbed by N(0, scale^2) around ``state`` (seeded)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield grasp.unpack(state, grasp.pack(state) + rng.normal(scale=scale, size=grasp.n))


def central_difference(
    grasp: Grasp, state: SystemState, function: Callable[[SystemState], np.ndarray | float]
) -> np.ndarray:
    """d function / d q~ (k, n) or (n,) by central differences through ``grasp.unpack``."""
    x0 = grasp.pack(state)
    columns = []
    for j in range(grasp.n):
        step = np.zeros(grasp.n)
        step[j] = STEP
        plus = np.asarray(function(grasp.unpack(state, x0 + step)), dtype=float)
        minus = np.asarray(function(grasp.unpack(state, x0 - step)), dtype=float)
        columns.append((plus - minus) / (2 * STEP))
    return np.stack(columns, axis=-1)


def assert_relative(actual: np.ndarray, expected: np.ndarray, tolerance: float = 1e-6) -> None:
    """``|actual - expected| <= tolerance * max(|expected|, 1)`` (max norms)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = max(float(np.max(np.abs(expected), initial=0.0)), 1.0)
    error = float(np.max(np.abs(actual - expected), initial=0.0))
    assert error <= tolerance * scale, f"error {error:.3e} > {tolerance:.0e} * {scale:.3e}"
