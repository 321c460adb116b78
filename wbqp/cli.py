"""The ``wbqp`` command."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from .errors import WbqpError


def _model(args: argparse.Namespace) -> int:
    from .model.robot import Robot

    robot = Robot.load(args.robot)
    print(robot.summary())
    if args.robot == "planar_bimanual":
        from .model.case_study import case_grasp, case_start_configuration
        from .model.state import SystemState

        grasp = case_grasp(robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
        q = case_start_configuration()
        eta = grasp.initial_eta(q, np.eye(3), np.zeros(3))
        state = SystemState.create(q, eta, np.full(4, 2.0 / 5e4))
        kinematics = grasp.evaluate(state)
        rows = grasp.rows()
        J = kinematics.jacobian[rows]
        G_T = kinematics.grasp_transpose[rows][:, list(grasp.twist_rows)]
        kind = grasp.classify(state)
        rank = int(np.linalg.matrix_rank(J, tol=1e-9))
        print()
        print("case-study start grasp (tips 1, 2 fixed, tips 3, 4 sliding; planar x, y, yaw):")
        print(f"  q~ = [q; eta_free]: {grasp.n} variables ({robot.nv} joints + {grasp.n_eta} eta)")
        print(f"  J~: {J.shape[0]} x {J.shape[1]}, rank {rank}")
        print(f"  G:  {G_T.shape[1]} x {G_T.shape[0]}")
        print(f"  redundancy degree (n - rank J~): {J.shape[1] - rank}")
        print(f"  per-finger redundancy dim null([J_F_i J_eta_i]): {kind.finger_redundancy}")
        print(f"  classification: {kind.label}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``wbqp``."""
    parser = argparse.ArgumentParser(
        prog="wbqp",
        description="Prioritized kinematic control of redundant dual-arm/hand systems.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    model = sub.add_parser("model", help="print a robot model summary and its start grasp")
    model.add_argument("robot", help="bundled robot name (planar_bimanual)")
    model.set_defaults(func=_model)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wbqp`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except WbqpError as exc:
        print(f"wbqp: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
