"""pink (``pip install pin-pink``) on the Alex fingertip IK problem: the weighted-QP peer.

pink solves one QP per tick, ``min sum_k c_k^2 |J_k dq + alpha_k e_k|^2`` under its limits,
``dq = v dt``. The same problem as :mod:`.ik_problem` in pink's terms:

* fingertip tasks: ``FrameTask(tip, position_cost=c_k, orientation_cost=0, gain=K dt)``
  (pink's gain is per tick: ``K = 10 /s`` at ``dt = 0.01 s`` is 0.1), posture:
  ``PostureTask(cost=c_3, gain=K_p dt)``;
* priorities as weights: ``c_k^2 = 1e4, 1e2, 1`` (the weighted QP of :mod:`.weighted`);
* limits: ``ConfigurationLimit(config_limit_gain=0.2)`` (our joint-limit damper closes 20 %
  of the gap per tick) and ``VelocityLimit``.

pink is optional: :func:`pink_available` says whether it is installed.
"""

from __future__ import annotations

import importlib.util
import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import SolverFailure

FloatArray = NDArray[np.float64]
LEVEL_COSTS_SQUARED = (1e4, 1e2, 1.0)
"""Squared pink costs of the three levels (as the weighted QP's weights)."""
LIMIT_GAIN = 0.2
"""pink's ``config_limit_gain``: the share of the gap to a limit one tick may close."""


def pink_available() -> bool:
    """Whether pink (``pin-pink``) is installed."""
    return importlib.util.find_spec("pink") is not None


class PinkIk:
    """pink's ``solve_ik`` on fingertip levels and a posture.

    Args:
        model: The Pinocchio model (pink works on the model's coordinates; the problem's
            robot has no coupling, so they are the controller's).
        levels: Fingertip frame names per level (two levels).
        q0: The posture target (model nq,).
        tip_gain: ``K`` of the fingertip tasks (1/s).
        posture_gain: ``K_p`` of the posture (1/s).
        dt: Control period (s).
        solver: qpsolvers backend of pink's QP.

    Raises:
        SolverFailure: if pink is not installed.
    """

    def __init__(
        self,
        model: Any,
        levels: Sequence[Sequence[str]],
        q0: FloatArray,
        tip_gain: float,
        posture_gain: float,
        dt: float,
        solver: str = "proxqp",
    ) -> None:
        if not pink_available():
            raise SolverFailure("pink is not installed (pip install pin-pink)")
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit

        self._pink = pink
        self.model = model
        self.data = model.createData()
        self.dt = float(dt)
        self.solver = solver
        self.tasks: dict[str, Any] = {}
        for cost_squared, tips in zip(LEVEL_COSTS_SQUARED, levels):
            for tip in tips:
                self.tasks[tip] = pink.tasks.FrameTask(
                    tip,
                    position_cost=math.sqrt(cost_squared),
                    orientation_cost=0.0,
                    gain=tip_gain * dt,
                )
        self.posture = pink.tasks.PostureTask(
            cost=math.sqrt(LEVEL_COSTS_SQUARED[len(levels)]), gain=posture_gain * dt
        )
        self.posture.set_target(np.array(q0, dtype=float))
        self.limits = [ConfigurationLimit(model, LIMIT_GAIN), VelocityLimit(model)]

    def velocity(self, q: FloatArray, targets: dict[str, FloatArray]) -> FloatArray:
        """One pink tick at ``q``: targets set, kinematics, QP; the velocity (nv,) (rad/s).

        Args:
            q: Configuration (model nq,).
            targets: World target position (3,) of each fingertip task.

        Raises:
            SolverFailure: when pink's QP fails (pink raises), or returns a non-finite v.
        """
        import pinocchio as pin

        pink = self._pink
        configuration = pink.Configuration(self.model, self.data, q, copy_data=False)
        for tip, target in targets.items():
            # the frame's own rotation as the target's: a pure position error (SE(3)'s log
            # would otherwise mix the orientation error into the translation rows)
            rotation = configuration.get_transform_frame_to_world(tip).rotation
            self.tasks[tip].set_target(pin.SE3(rotation, np.asarray(target, dtype=float)))
        muted = logging.root.manager.disable
        logging.disable(logging.WARNING)  # pink logs every limit it sees exceeded
        try:
            v = pink.solve_ik(
                configuration,
                [*self.tasks.values(), self.posture],
                self.dt,
                solver=self.solver,
                limits=self.limits,
                safety_break=False,
            )
        except Exception as exc:  # pink raises its own types (NoSolutionFound, ...)
            raise SolverFailure(f"pink: {type(exc).__name__}: {exc}") from exc
        finally:
            logging.disable(muted)
        if not np.all(np.isfinite(v)):
            raise SolverFailure("pink returned a non-finite velocity")
        return np.asarray(v, dtype=float)
