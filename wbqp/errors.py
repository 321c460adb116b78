"""Exceptions raised by wbqp.

Every error wbqp raises on purpose derives from :class:`WbqpError`. Subclasses carry the
offending value and, where there is a finite set of valid choices, list them, so that a
message reads like ``UnknownFrame: 'tip_5' (known: tip_1, tip_2, tip_3, tip_4)``.
"""

from __future__ import annotations

from collections.abc import Iterable


class WbqpError(Exception):
    """Root of every exception raised by wbqp."""


class InvalidInput(WbqpError, ValueError):
    """An argument has the wrong shape, type, or a non-finite value."""


class UnknownName(WbqpError, LookupError):
    """A name (frame, joint, backend, ...) is not among the known ones.

    Attributes:
        name: The name that was asked for.
        known: The valid names.
    """

    kind = "name"

    def __init__(self, name: object, known: Iterable[object]):
        self.name = name
        self.known = sorted(str(k) for k in known)
        listing = ", ".join(self.known) if self.known else "none"
        super().__init__(f"unknown {self.kind} {name!r} (known: {listing})")

    def __str__(self) -> str:  # LookupError would repr() the message otherwise
        return str(self.args[0])


class UnknownFrame(UnknownName):
    """A frame name is not in the robot model."""

    kind = "frame"


class UnknownJoint(UnknownName):
    """A joint name is not in the robot model."""

    kind = "joint"


class UnknownRobot(UnknownName):
    """A robot name is neither a bundled robot nor an example-robot-data robot."""

    kind = "robot"


class UnknownBackend(UnknownName):
    """A QP backend is not installed or not supported."""

    kind = "backend"


class UnknownSolver(UnknownName):
    """A hierarchy solver name is not supported."""

    kind = "solver"


class UnknownTask(UnknownName):
    """A task or constraint name is not in the stack."""

    kind = "task"


class UnknownScenario(UnknownName):
    """A scenario name is neither bundled nor an existing file."""

    kind = "scenario"


class UnknownPlant(UnknownName):
    """A plant name is not supported."""

    kind = "plant"


class ModelFileError(WbqpError, FileNotFoundError):
    """A robot description file is missing or cannot be parsed."""


class ChartDomainError(WbqpError, ValueError):
    """Surface coordinates lie outside the domain of their chart."""


class InvalidLevel(WbqpError, ValueError):
    """A hierarchy level is malformed (shapes, non-finite entries, lower > upper)."""


class InfeasibleConstraints(WbqpError):
    """The hard constraints of a hierarchy admit no solution."""


class SolverFailure(WbqpError):
    """A QP solver failed to produce a usable solution, even after retries and fallbacks."""


class ScenarioError(WbqpError, ValueError):
    """A scenario file is malformed: unknown key, wrong type, or missing field."""


class RecordError(WbqpError, ValueError):
    """A run record is malformed or truncated."""


class SimulationDiverged(WbqpError):
    """The plant's state became non-finite or physically impossible."""


class ObjectLost(WbqpError):
    """The plant's object is farther from its desired pose than the grasp can explain."""


class ClusterUnavailable(WbqpError, RuntimeError):
    """A campaign's Dask cluster cannot be used: dask is not installed, or no scheduler answers."""
