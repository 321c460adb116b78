"""Random strict hierarchies and slowly changing streams of them, for tests and benchmarks.

A stream imitates a control loop: every tick the matrices and bounds drift a little
(smooth sinusoids of time), the structure (number of rows, kinds, rank) stays the same, so
warm starts are meaningful. Everything is seeded (``numpy.random.default_rng``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInput
from .level import Level

FloatArray = NDArray[np.float64]

KINDS = ("equality", "lower", "upper", "interval")


@dataclass(frozen=True)
class LevelSpec:
    """Shape of one random level.

    Attributes:
        rows: Number of rows.
        kind: ``"equality"`` (``A x = b``), ``"lower"`` (``A x >= lower``, one-sided),
            ``"upper"`` (``A x <= upper``) or ``"interval"`` (``lower <= A x <= upper``).
        rank: Rank of ``A`` (``None``: full rank ``min(rows, n)``); smaller makes the level
            rank-deficient (and, with generic ``b``, inconsistent).
        scale: Size of the targets; larger pushes the solution against the box.
    """

    rows: int
    kind: str = "equality"
    rank: int | None = None
    scale: float = 1.0


@dataclass(frozen=True)
class HierarchyProblem:
    """One hierarchy: prioritised ``levels`` under hard ``constraints`` on ``n`` variables."""

    n: int
    levels: tuple[Level, ...]
    constraints: tuple[Level, ...]


def default_specs(n: int) -> tuple[LevelSpec, ...]:
    """Five levels like a whole-body controller's, sized for ``n`` variables.

    1. main task, equalities (``~n/4`` rows); 2. a rank-deficient equality task
    (``~n/6`` rows, rank one less); 3. a one-sided inequality level (``~n/5`` rows);
    4. an equality task (``~n/4`` rows) that conflicts with the box; 5. a posture task
    ``x = x_ref`` on all ``n`` variables (over-determined with respect to what is left).
    """
    r1 = max(2, n // 4)
    r2 = max(2, n // 6)
    r3 = max(2, n // 5)
    return (
        LevelSpec(r1, "equality", scale=1.0),
        LevelSpec(r2, "equality", rank=r2 - 1, scale=1.0),
        LevelSpec(r3, "lower", scale=1.5),
        LevelSpec(r1, "equality", scale=2.0),
        LevelSpec(n, "equality", scale=1.5),
    )


class HierarchyStream:
    """Endless stream of slowly changing random hierarchies with a hard box.

    At tick ``k`` (time ``t = k dt``) every matrix is ``A0 + drift sin(omega t + phi) A1``
    and every target ``b0 + drift sin(omega' t + phi') b1`` (entry-wise phases), with a hard
    box ``-box <= x <= box``.

    Args:
        n: Number of variables.
        seed: Seed of ``numpy.random.default_rng``.
        specs: The levels (default: :func:`default_specs`).
        box: Half-width of the hard box on ``x``.
        drift: Relative amplitude of the changes.
        dt: Tick period (s).
        omega: Angular frequency of the changes (rad/s).
    """

    def __init__(
        self,
        n: int,
        seed: int = 0,
        specs: Sequence[LevelSpec] | None = None,
        box: float = 1.0,
        drift: float = 0.05,
        dt: float = 2e-3,
        omega: float = 3.0,
    ) -> None:
        if n <= 0:
            raise InvalidInput(f"n must be positive, got {n}")
        self.n = n
        self.specs = tuple(default_specs(n) if specs is None else specs)
        for spec in self.specs:
            if spec.kind not in KINDS:
                raise InvalidInput(f"unknown level kind {spec.kind!r} (known: {', '.join(KINDS)})")
        self.box = float(box)
        self.drift = float(drift)
        self.dt = float(dt)
        self.omega = float(omega)
        rng = np.random.default_rng(seed)
        self._data = [self._draw(spec, rng) for spec in self.specs]
        self.tick = 0

    def _draw(self, spec: LevelSpec, rng: np.random.Generator) -> dict[str, FloatArray]:
        m, n = spec.rows, self.n
        rank = min(m, n) if spec.rank is None else spec.rank
        if spec.kind == "equality" and m == n and spec.rank is None:
            A0 = np.eye(n)  # posture-like
        else:
            A0 = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n)) / np.sqrt(n)
        A1 = rng.standard_normal((m, n)) / np.sqrt(n)
        if spec.rank is not None:  # keep the rank deficiency through the drift
            A1 = A0 * rng.standard_normal()
        target = rng.uniform(-spec.scale, spec.scale, n) * self.box
        return {
            "A0": A0,
            "A1": A1,
            "b0": A0 @ target + 0.1 * rng.standard_normal(m),
            "b1": rng.standard_normal(m) * spec.scale * 0.3,
            "phase_A": np.array([rng.uniform(0, 2 * np.pi)]),
            "phase_b": rng.uniform(0, 2 * np.pi, m),
            "width": np.abs(rng.standard_normal(m)) * 0.2,
        }

    def problem(self, tick: int) -> HierarchyProblem:
        """The hierarchy at tick ``tick`` (deterministic)."""
        t = tick * self.dt
        levels = []
        for index, (spec, d) in enumerate(zip(self.specs, self._data)):
            A = d["A0"] + self.drift * np.sin(self.omega * t + d["phase_A"][0]) * d["A1"]
            b = d["b0"] + self.drift * np.sin(1.3 * self.omega * t + d["phase_b"]) * d["b1"] * 10
            name = f"L{index + 1}-{spec.kind}"
            if spec.kind == "equality":
                levels.append(Level(A, b, b, name=name))
            elif spec.kind == "lower":
                levels.append(Level(A, b, np.full(spec.rows, np.inf), name=name))
            elif spec.kind == "upper":
                levels.append(Level(A, np.full(spec.rows, -np.inf), b, name=name))
            else:
                levels.append(Level(A, b - d["width"], b + d["width"], name=name))
        box = Level.box(self.n, -self.box, self.box)
        return HierarchyProblem(self.n, tuple(levels), (box,))

    def __iter__(self) -> Iterator[HierarchyProblem]:
        return self

    def __next__(self) -> HierarchyProblem:
        problem = self.problem(self.tick)
        self.tick += 1
        return problem


def hierarchy_stream(n: int, steps: int, seed: int = 0, **options: float) -> list[HierarchyProblem]:
    """The first ``steps`` problems of a :class:`HierarchyStream` (``options`` passed on)."""
    stream = HierarchyStream(n, seed=seed, **options)  # type: ignore[arg-type]
    return [stream.problem(k) for k in range(steps)]
