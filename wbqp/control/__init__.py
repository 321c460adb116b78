"""Stage 1 (closed-loop inverse kinematics) and the task stack."""

from .clik import Command, Controller, Diagnostics, build_controller
from .phases import PhaseSupervisor
from .stack import ProjectionInputs, TaskStack

__all__ = [
    "Command",
    "Controller",
    "Diagnostics",
    "PhaseSupervisor",
    "ProjectionInputs",
    "TaskStack",
    "build_controller",
]
