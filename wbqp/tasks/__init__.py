"""Tasks over the extended configuration ``q~ = [q; eta_free]`` (one per file)."""

from .base import Task, TaskRows
from .com import ComTask
from .fingertip_position import FingertipPositionTask
from .frame import FrameTask
from .manipulability import ManipulabilityTask
from .object_pose import ObjectPoseTask
from .palm_distance import PalmDistanceTask
from .position_box import PositionBoxTask, PositionSource
from .posture import PostureTask
from .relative_frame import RelativeFrameTask
from .residuals import ForceResidualTask, MomentResidualTask

__all__ = [
    "ComTask",
    "FingertipPositionTask",
    "ForceResidualTask",
    "FrameTask",
    "ManipulabilityTask",
    "MomentResidualTask",
    "ObjectPoseTask",
    "PalmDistanceTask",
    "PositionBoxTask",
    "PositionSource",
    "PostureTask",
    "RelativeFrameTask",
    "Task",
    "TaskRows",
]
