"""The planar object-exchange case study (docs/case-study.md): object, start configuration, grasp.

These are the defaults of ``scenarios/object_exchange.toml``; tests and examples use them to
build the case-study grasp without a scenario file.
"""

from __future__ import annotations

import numpy as np

from .._validate import FloatArray
from ..errors import InvalidInput, UnknownFrame
from .contact import Contact, ContactType
from .grasp import PLANAR_TWIST_ROWS, Grasp
from .robot import Robot
from .surfaces import RoundedRectangle

Q_A = np.array([0.587, -1.177, 0.306, 1.404, -1.658, -0.887, 1.597])
"""Gripper A's approximate start configuration (rad): tips 1, 2 on the flats at x = -0.035."""

Q_B0 = np.array([-0.903, 1.391, -0.013, -1.094, 1.658, 0.757, -1.206])
"""Gripper B's start configuration (rad): tips 3, 4 near the right corner arcs."""

CASE_TIPS = ("tip_1", "tip_2", "tip_3", "tip_4")
"""The fingertips of the case study's contacts, in contact order."""

PAD_REST_LENGTH = 0.005  # m
PAD_STIFFNESS = 5e4  # N/m
PAD_DAMPING = 5.0  # N s/m


def case_object() -> RoundedRectangle:
    """The 0.14 x 0.08 m rounded rectangle, corner radius 0.02 m, extruded 0.04 m."""
    return RoundedRectangle(flat_half_x=0.05, flat_half_y=0.02, radius=0.02, height=0.04)


def case_grasp(
    robot: Robot, holding: tuple[str, ...] = ("tip_1", "tip_2"), sliding: tuple[str, ...] = ()
) -> Grasp:
    """The four planar contacts of the case study; ``holding`` fixed, ``sliding`` sliding.

    Contacts not named in either are inactive (planar sliding type, ready for the approach).

    Raises:
        UnknownFrame: for a name that is not one of :data:`CASE_TIPS` (listing them).
        InvalidInput: if ``holding`` or ``sliding`` is a string instead of a tuple of
            names, or a tip is named in both.
    """
    for name, tips in (("holding", holding), ("sliding", sliding)):
        if isinstance(tips, str):
            raise InvalidInput(f"{name} must be a tuple of tip names, got the string {tips!r}")
        for tip in tips:
            if tip not in CASE_TIPS:
                raise UnknownFrame(tip, CASE_TIPS)
    both = sorted(set(holding) & set(sliding))
    if both:
        raise InvalidInput(f"{', '.join(both)} named in both holding and sliding")
    surface = case_object()
    contacts, active = [], []
    for tip in CASE_TIPS:
        kind = ContactType.PLANAR_FIXED if tip in holding else ContactType.PLANAR_SLIDING
        contacts.append(Contact(tip, surface, kind, PAD_REST_LENGTH, PAD_STIFFNESS, PAD_DAMPING))
        active.append(tip in holding or tip in sliding)
    return Grasp(robot, contacts, active, PLANAR_TWIST_ROWS)


def case_start_configuration() -> FloatArray:
    """``[q_A; q_B0]`` (14,), the approximate start of the case study."""
    return np.concatenate([Q_A, Q_B0])
