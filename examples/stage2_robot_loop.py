"""Both stages in a real-robot loop: read joints and forces, send torques.

A robot driver gives joint positions ``q``, velocities ``qdot`` and the fingertip force
sensors' normal forces, and takes joint torques. Stage 1
(:class:`wbqp.Controller`, eq. 12) runs at 100 Hz and plans references ``q_d``, ``qdot_d``
and desired normal forces ``f_d``; stage 2
(:class:`wbqp.control.stage2.Stage2Controller`, eq. 13) takes them once per tick
(``command``) and runs at the torque loop's rate from what the sensors read (``torques``),
moving ``q_d`` along the tick:

    tau_i = J_i^T (k_P dp_i + f_di + k_F df_ni + k_I int df_ni) - k_d (qdot_i - qdot_di) + g_i

The contact normals stage 2 needs come from stage 1's model (the object surface at the
planned contact points). Nothing here depends on PyBullet: this is the call pattern
:func:`wbqp.simulate` runs on the PyBullet plant (:func:`wbqp.control.stage2.run_tick`),
with the plant's ``sense()`` and ``step(tau)`` replaced by a driver's. Stage 2 is explicit
here: its torques are held over its period, so the period must be short for its gains (here
0.5 ms; held over 2 ms the finger damping ``k_d`` destabilises the fingers, see
:mod:`wbqp.control.force`; the PyBullet plant takes 2 ms steps as it integrates stage 2's
``derivatives()`` implicitly).

``FakeRobot`` stands in for the driver: Pinocchio's forward dynamics of the planar robot,
the object clamped in place, and each fingertip pad a spring-damper (the scenario's
``[pads]``) against the object surface, whose force is what its "sensor" reads. Replace it
by your robot's driver, with the same three calls.

Run: python examples/stage2_robot_loop.py
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import wbqp
from wbqp.control.force import ForceGains
from wbqp.control.stage2 import Stage2Controller
from wbqp.model.state import SystemState


class FakeRobot:
    """A simulated driver: ``read()`` the joints and force sensors, ``send(tau)`` torques.

    Args:
        scenario: The scenario (robot, object, pads).
        q: Initial joint positions (nq,) (rad).
        period: The torque loop's period (s): :meth:`send` holds the torques that long.
        physics_step: Integration step of the fake physics (s).
    """

    def __init__(
        self, scenario: wbqp.Scenario, q: np.ndarray, period: float, physics_step: float = 1e-4
    ):
        self.robot = scenario.load_robot()
        self.model = self.robot.model
        self.data = self.model.createData()
        self.q, self.qdot = q.copy(), np.zeros(self.model.nv)
        self.steps = max(1, round(period / physics_step))
        self.step = period / self.steps
        self.surface = scenario.object_surface()
        self.rotation, self.position = scenario.object_pose()
        pads = scenario["pads"]
        self.rest, self.k, self.d = pads["rest_length"], pads["stiffness"], pads["damping"]
        self.tips = [self.model.getFrameId(t) for t in self.robot.fingertips]
        self._forces, self._wrench = self._pads()

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions (rad), velocities (rad/s) and sensed normal forces (N)."""
        return self.q.copy(), self.qdot.copy(), self._forces.copy()

    def send(self, tau: np.ndarray) -> None:
        """Apply the torques (N m) for one period (semi-implicit Euler physics steps)."""
        for _ in range(self.steps):
            qddot = pin.aba(self.model, self.data, self.q, self.qdot, tau + self._wrench)
            self.qdot = self.qdot + self.step * qddot
            self.q = pin.integrate(self.model, self.q, self.step * self.qdot)
            self._forces, self._wrench = self._pads()

    def _pads(self) -> tuple[np.ndarray, np.ndarray]:
        """Pad forces ``max(0, k dl + d dl_dot)`` along the outward normals, and ``J^T f``."""
        pin.computeJointJacobians(self.model, self.data, self.q)
        pin.updateFramePlacements(self.model, self.data)
        forces, generalized = np.zeros(len(self.tips)), np.zeros(self.model.nv)
        for k, frame in enumerate(self.tips):
            J = pin.getFrameJacobian(self.model, self.data, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
            local = self.rotation.T @ (self.data.oMf[frame].translation - self.position)
            gap, nx, ny = self.surface.nearest_in_plane(local[0], local[1])
            normal = self.rotation @ np.array([nx, ny, 0.0])
            compression, rate = self.rest - gap, -(normal @ (J @ self.qdot))
            if compression > 0.0:
                forces[k] = max(0.0, self.k * compression + self.d * rate)
                generalized += J.T @ (forces[k] * normal)  # the object pushes the tip out
        return forces, generalized


def contact_normals(controller: wbqp.Controller, state: SystemState) -> np.ndarray:
    """World outward normals (N, 3) at stage 1's planned contacts (zero where inactive)."""
    grasp = controller.grasp
    normals = np.zeros((len(grasp.robot.fingertips), 3))
    if grasp.active_indices:
        contacts = grasp.evaluate(state).contacts
        for index, kinematics in zip(grasp.active_indices, contacts):
            tip = grasp.robot.fingertips.index(grasp.contacts[index].tip)
            normals[tip] = state.object_rotation @ kinematics.normal_object_frame
    return normals


def main(duration: float = 0.3, torque_period: float = 5e-4) -> np.ndarray:
    """Run both stages for ``duration`` s; return the last desired and sensed forces (2, N)."""
    scenario = wbqp.load_scenario("object_exchange").for_plant("bullet")  # stage 1 at 100 Hz
    stage1 = wbqp.Controller.from_scenario(scenario)
    gains = ForceGains.from_mapping(scenario["force_control"])
    stage2 = Stage2Controller(stage1.grasp.robot, gains, period=torque_period)
    stage2.reset(stage1.state.q)  # q_d starts where the robot is
    robot = FakeRobot(scenario, stage1.state.q, period=torque_period)
    substeps = round(stage1.dt / torque_period)
    t = 0.0
    for _ in range(round(duration / stage1.dt)):
        if stage1.phases is not None:  # the scenario's phase script: approach, reconfigure ...
            stage1.phases.update(stage1.state.time, stage1)
        command = stage1.step()  # q_d, qdot_d, f_d of the next 10 ms
        normals = contact_normals(stage1, command.state).tolist()
        stage2.command(command, steps=substeps)  # q_d moves along the tick's steps
        for _ in range(substeps):  # the torque loop
            q, qdot, sensed = robot.read()
            robot.send(stage2.torques(t, q, qdot, sensed.tolist(), normals))
            t += torque_period
    q_ref = command.q
    q, _, sensed = robot.read()
    model = stage1.grasp.robot
    tip_error = max(
        np.linalg.norm(model.frame_position(t, q) - model.frame_position(t, q_ref))
        for t in model.fingertips
    )
    periods_ms = stage1.dt * 1e3, torque_period * 1e3
    print(f"{duration} s: stage 1 every {periods_ms[0]:g} ms, stage 2 every {periods_ms[1]:g} ms")
    print(f"desired normal forces f_d (N): {np.array2string(command.forces, precision=3)}")
    print(f"sensed normal forces  f_m (N): {np.array2string(sensed, precision=3)}")
    print(f"largest fingertip distance from its reference: {tip_error * 1e3:.3f} mm")
    return np.array([command.forces, sensed])


if __name__ == "__main__":
    main()
