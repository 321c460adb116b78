"""Fault injection: sensor faults, model mismatch, lost contacts, solver and input faults.

A scenario's ``[faults]`` section (:data:`~wbqp.faults.plan.SCHEMA`) declares them;
:func:`wbqp.simulate` injects them (:class:`FaultInjector`) and records every event;
``wbqp stress`` runs randomised campaigns of them.
"""

from .injector import FaultInjector
from .mismatch import perturbed_urdf, plant_robot, plant_scenario
from .plan import KINDS, PLANT_ONLY, SCHEMA, STATIC, TRANSIENT, FaultPlan

__all__ = [
    "KINDS",
    "PLANT_ONLY",
    "SCHEMA",
    "STATIC",
    "TRANSIENT",
    "FaultInjector",
    "FaultPlan",
    "perturbed_urdf",
    "plant_robot",
    "plant_scenario",
]
