"""The plant's per-substep fast paths against the straightforward formulas (bit for bit)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbqp.control.force import ForceGains, ParallelForceController, internal_force_error
from wbqp.plants.bullet import BulletPlant

from .conftest import F_D, Refs

TIP_1_FINGER = [3, 4]


def reference_torques(
    ctrl: ParallelForceController,
    integral: np.ndarray,
    q: np.ndarray,
    qdot: np.ndarray,
    q_ref: np.ndarray,
    qdot_ref: np.ndarray,
    f_d: np.ndarray,
    f_m: np.ndarray,
    normals: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 13 and the integral update as array formulas: (torques, new integral)."""
    g, model = ctrl.gains, ctrl.robot.model
    data = model.createData()
    tips = ctrl.kinematics(q, qdot)
    demand = f_d > 0.0
    error = np.where(demand, f_d - f_m, 0.0)
    integrand = error
    if g.internal_integral:
        integrand = internal_force_error(error, tips.positions, normals, demand & (f_m > 0.0))
    bound = g.integral_limit / g.integral
    integral = np.where(demand, np.clip(integral + integrand * dt, -bound, bound), 0.0)
    push = np.where(demand, f_d + g.force * error + g.integral * integral, 0.0)
    normal_force = -push[:, None] * normals
    force = g.position * (ctrl.reference_positions(q_ref) - tips.positions) + normal_force
    J = tips.jacobians[:, :3, :].reshape(-1, model.nv)
    tau = force.ravel() @ (J * ctrl._finger_rows)
    tau -= g.damping * ctrl._finger_columns * (qdot - qdot_ref)
    mass = pin.crba(model, data, q)[ctrl._arm_upper]
    arm = ctrl.arm_joints
    arm_tau = mass @ (g.arm_stiffness * (q_ref - q) + g.arm_damping * (qdot_ref - qdot))[arm]
    if g.arm_force_feedforward:
        arm_tau += normal_force.ravel() @ J[:, arm]
    tau[arm] += arm_tau
    return tau + pin.computeGeneralizedGravity(model, data, q), integral


@pytest.mark.parametrize(
    "gains",
    [ForceGains(), ForceGains(internal_integral=False, arm_force_feedforward=False)],
)
def test_tick_law_is_the_array_formula_over_substeps(robot, scenario, gains):
    rng = np.random.default_rng(7)
    q_ref = scenario.start_q + rng.normal(scale=0.02, size=14)
    qdot_ref = rng.normal(scale=0.1, size=14)
    f_d = np.array([F_D, F_D, 0.5, 0.0])
    dt = 0.25e-3
    ctrl = ParallelForceController(robot, gains)
    law = ctrl._law(q_ref, qdot_ref, f_d, dt)  # the references fixed for all substeps
    reference = ParallelForceController(robot, gains)
    integral = np.zeros(4)
    for _ in range(6):
        q = q_ref + rng.normal(scale=0.01, size=14)
        qdot = rng.normal(scale=0.2, size=14)
        f_m = np.array([F_D + 0.09, F_D - 0.01, 0.0, 0.3]) + rng.normal(scale=0.05, size=4)
        angles = rng.uniform(0.0, 2 * np.pi, 4)
        normals = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(4)])
        tips = ctrl.kinematics(q, qdot)
        tau = law(q, qdot, f_m.tolist(), normals.tolist(), tips, tips.positions.tolist())
        expected, integral = reference_torques(
            reference, integral, q, qdot, q_ref, qdot_ref, f_d, f_m, normals, dt
        )
        assert np.array_equal(tau, expected)
        assert np.array_equal(ctrl.integral, integral)
    assert np.abs(integral).max() > 0.0
    # the public one-step call is the same law
    public = ParallelForceController(robot, gains)
    q, f_m = q_ref + 0.003, np.array([F_D, 1.5, 0.4, 0.0])
    expected, _ = reference_torques(
        reference, np.zeros(4), q, qdot_ref, q_ref, qdot_ref, f_d, f_m, normals, dt
    )
    tau = public.torques(q, qdot_ref, q_ref, qdot_ref, f_d, f_m, normals, dt)
    assert np.array_equal(tau, expected)


class ChartOnly:
    """A surface seen only through its chart: the plant's generic (array) pad path."""

    def __init__(self, surface):
        self._surface = surface

    def project(self, point):
        return self._surface.project(point)

    def evaluate(self, xi):
        return self._surface.evaluate(xi)


def test_scalar_pads_match_the_generic_array_pads(scenario, robot, one_finger):
    _, q_ref = one_finger
    qdot = np.zeros(14)
    qdot[TIP_1_FINGER] = [0.3, -0.2]  # the tip slides and presses: friction and damping
    with BulletPlant(scenario, robot=robot, friction=0.5) as plant:
        plant.reset(q_ref, qdot)
        scalar = plant._evaluate().pad
        assert scalar.touching[0] and np.abs(scalar.friction[0]).max() > 1e-3
        plant.surface = ChartOnly(plant.surface)
        generic = plant._current().pad  # a new surface: evaluated again, on arrays
        for name in ("gap", "compression", "compression_rate", "normal_force"):
            assert np.allclose(getattr(scalar, name), getattr(generic, name), atol=1e-9), name
        for name in ("normal", "point", "friction", "relative_velocity", "offset"):
            assert np.allclose(getattr(scalar, name), getattr(generic, name), atol=1e-9), name
        assert scalar.touching == generic.touching


def run(plant: BulletPlant, refs: Refs, frictions: list[float], *, reevaluate: bool):
    """Ticks with friction switches; ``reevaluate`` drops the kept evaluation each tick."""
    for mu in frictions:
        plant.set_friction(mu)
        if reevaluate:
            plant._evaluation = None
        plant.apply(refs)
    m = plant.measure()
    return np.concatenate([m.q, m.qdot, m.forces, m.object_position, plant.torques])


def test_kept_evaluation_is_the_evaluation_of_the_state(scenario, robot, one_finger):
    _, q_ref = one_finger
    qdot = np.zeros(14)
    qdot[TIP_1_FINGER] = [0.3, -0.2]
    refs = Refs(q_ref, np.zeros(14), np.array([F_D, 0.0, 0.0, 0.0]))
    frictions = [0.0, 0.0, 0.5, 0.5, 0.0]
    states = []
    for reevaluate in (False, True):
        with BulletPlant(scenario, robot=robot, force_noise=0.01, seed=4) as plant:
            plant.reset(q_ref, qdot)
            states.append(run(plant, refs, frictions, reevaluate=reevaluate))
    assert np.array_equal(states[0], states[1])
    # the switches matter: without them the run differs
    with BulletPlant(scenario, robot=robot, force_noise=0.01, seed=4) as plant:
        plant.reset(q_ref, qdot)
        assert not np.allclose(run(plant, refs, [0.0] * 5, reevaluate=False), states[0])
