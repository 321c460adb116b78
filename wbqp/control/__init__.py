"""Stage 1 (closed-loop inverse kinematics), the task stack, and stage 2's controller."""

from .clik import Command, Controller, Diagnostics, build_controller
from .phases import PhaseSupervisor
from .stack import ProjectionInputs, TaskStack
from .stage2 import Reading, Stage2Controller, run_tick

__all__ = [
    "Command",
    "Controller",
    "Diagnostics",
    "PhaseSupervisor",
    "ProjectionInputs",
    "Reading",
    "Stage2Controller",
    "TaskStack",
    "build_controller",
    "run_tick",
]
