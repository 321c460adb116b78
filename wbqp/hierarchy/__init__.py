"""Robot-agnostic hierarchy solvers: plain numpy in, numpy out.

* :class:`Level`: rows ``lower <= A x <= upper`` sharing one priority.
* :class:`HierarchySolver` / :func:`solve`: the strict lexicographic cascade of QPs
  (ProxSuite, warm-started; or any backend of :func:`available_backends`).
* :class:`AugmentedProjection`: the paper's augmented-projection law (eqs. 14, 21).
* :class:`TaskSequencer`: the paper's three-layer task sequencing (eqs. 16-20).
"""

from __future__ import annotations

from .backends import available_backends
from .cascade import HierarchySolver, solve
from .level import Level
from .projection import AugmentedProjection, ProjectionResult, SecondaryTask
from .solution import Solution
from .supervisor import SequencerEvent, SequencerStep, SupervisedTask, TaskSequencer

__all__ = [
    "AugmentedProjection",
    "HierarchySolver",
    "Level",
    "ProjectionResult",
    "SecondaryTask",
    "SequencerEvent",
    "SequencerStep",
    "Solution",
    "SupervisedTask",
    "TaskSequencer",
    "available_backends",
    "solve",
]
