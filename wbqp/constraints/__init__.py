"""wbqp.constraints: hard velocity rows for the hierarchy and costs for the projection law.

Each constraint gives rows ``lower <= C q~dot <= upper`` (:meth:`Constraint.compute_rows`)
and a cost ``C(q~) >= 0`` with its exact gradient over ``q~`` (eqs. 15, 21, 27-29).
"""

from .base import Constraint
from .contact_domain import ContactDomain
from .contact_speed import ContactSpeed
from .finger_distance import FingerDistance, PairDistance, tip_pairs_that_can_meet
from .hand_clearance import HandClearance, hand_geometries
from .joint_limits import JointLimits
from .object_clearance import LinkClearance, ObjectClearance, object_shape

__all__ = [
    "Constraint",
    "ContactDomain",
    "ContactSpeed",
    "FingerDistance",
    "HandClearance",
    "JointLimits",
    "LinkClearance",
    "ObjectClearance",
    "PairDistance",
    "hand_geometries",
    "object_shape",
    "tip_pairs_that_can_meet",
]
