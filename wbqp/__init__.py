"""wbqp: prioritized kinematic control of redundant dual-arm/hand manipulation systems.

Importing :mod:`wbqp` is cheap: heavy modules (Pinocchio, ProxSuite, PyBullet, Meshcat)
load only when the names that need them are first used.
"""

from __future__ import annotations

import importlib
from typing import Any

from .errors import WbqpError

__version__ = "0.1.0"

_LAZY = {
    "Robot": "wbqp.model.robot",
    "Grasp": "wbqp.model.grasp",
    "Controller": "wbqp.control.clik",
    "build_controller": "wbqp.control.clik",
    "TaskStack": "wbqp.control.stack",
    "load_scenario": "wbqp.scenario",
    "Scenario": "wbqp.scenario",
    "simulate": "wbqp.simulation",
    "Record": "wbqp.record",
    "plot_paper_figures": "wbqp.plots",
    "solve_ik": "wbqp.ik",
    "IKSolver": "wbqp.ik",
}
_SUBPACKAGES = ("model", "tasks", "constraints", "hierarchy", "control", "plants")

__all__ = ["WbqpError", "__version__", *_LAZY, *_SUBPACKAGES]


def __getattr__(name: str) -> Any:
    if name in _SUBPACKAGES:
        return importlib.import_module(f"wbqp.{name}")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'wbqp' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
