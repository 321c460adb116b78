"""Tasks over the extended configuration ``q~ = [q; eta_free]`` (one per file)."""

from .base import Task, TaskRows
from .fingertip_position import FingertipPositionTask
from .manipulability import ManipulabilityTask
from .object_pose import ObjectPoseTask
from .palm_distance import PalmDistanceTask
from .posture import PostureTask
from .residuals import ForceResidualTask, MomentResidualTask

__all__ = [
    "FingertipPositionTask",
    "ForceResidualTask",
    "ManipulabilityTask",
    "MomentResidualTask",
    "ObjectPoseTask",
    "PalmDistanceTask",
    "PostureTask",
    "Task",
    "TaskRows",
]
