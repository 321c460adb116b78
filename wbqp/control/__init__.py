"""Stage 1 (closed-loop inverse kinematics) and the task stack."""

from .clik import Command, Controller, Diagnostics
from .stack import ProjectionInputs, TaskStack

__all__ = ["Command", "Controller", "Diagnostics", "ProjectionInputs", "TaskStack"]
