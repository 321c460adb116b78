"""The planar object-exchange case study (docs/case-study.md): object, start configuration, grasp.

Nothing here is a number of its own: every value is read from the bundled scenario
``scenarios/object_exchange.toml`` (its ``[robot] start_q``, ``[object]``, ``[pads]`` and
``[[contacts]]``), the one place the case study is written down. Tests and examples use
these helpers to build the case-study grasp without the rest of a scenario.
"""

from __future__ import annotations

from .._validate import FloatArray
from ..errors import InvalidInput, UnknownFrame
from ..scenario import load_scenario
from .contact import Contact, ContactType
from .grasp import PLANAR_TWIST_ROWS, Grasp
from .robot import Robot
from .surfaces import RoundedRectangle

_SCENARIO = load_scenario("object_exchange")

Q_A: FloatArray = _SCENARIO.start_q[:7]
"""Gripper A's approximate start configuration (rad): tips 1, 2 on the flats at x = -0.035."""

Q_B0: FloatArray = _SCENARIO.start_q[7:]
"""Gripper B's start configuration (rad): tips 3, 4 near the right corner arcs."""

CASE_TIPS: tuple[str, ...] = tuple(entry["tip"] for entry in _SCENARIO["contacts"])
"""The fingertips of the case study's contacts, in contact order."""

PAD_REST_LENGTH: float = _SCENARIO["pads"]["rest_length"]  # m
PAD_STIFFNESS: float = _SCENARIO["pads"]["stiffness"]  # N/m
PAD_DAMPING: float = _SCENARIO["pads"]["damping"]  # N s/m


def case_object() -> RoundedRectangle:
    """The 0.14 x 0.08 m rounded rectangle, corner radius 0.02 m, extruded 0.04 m."""
    surface = _SCENARIO.object_surface()
    assert isinstance(surface, RoundedRectangle)
    return surface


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
    return _SCENARIO.start_q
