import numpy as np
import pytest

from wbqp.errors import InvalidInput, UnknownFrame
from wbqp.model.case_study import case_grasp, case_object, case_start_configuration
from wbqp.model.contact import Contact, ContactType
from wbqp.model.grasp import Grasp
from wbqp.model.rotations import log3, rot_z
from wbqp.model.state import SystemState
from wbqp.model.surfaces import Sphere

H = 1e-6


def make_state(grasp, q, R_o=None, p_o=None, dl=2e-5):
    R_o = np.eye(3) if R_o is None else R_o
    p_o = np.zeros(3) if p_o is None else p_o
    eta = grasp.initial_eta(q, R_o, p_o)
    n = len(grasp.contacts)
    return SystemState.create(q, eta, np.full(n, dl), R_o, p_o)


def chain_poses(grasp, state):
    gk = grasp.evaluate(state)
    return [(ck.rotation_object, ck.position_object) for ck in gk.contacts]


@pytest.fixture(scope="module")
def four_contacts(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    return grasp, make_state(grasp, case_start_configuration())


def random_states(grasp, state, count=3, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        x = grasp.pack(state) + rng.normal(scale=0.05, size=grasp.n)
        yield grasp.unpack(state, x)


def test_extended_jacobian_matches_finite_differences(four_contacts):
    """J~ dq~ = G^T dv_o for every chain (eq. 11), at random configurations."""
    grasp, state0 = four_contacts
    for state in random_states(grasp, state0):
        gk = grasp.evaluate(state)
        x0 = grasp.pack(state)
        for j in range(grasp.n):
            step = np.zeros(grasp.n)
            step[j] = H
            plus = chain_poses(grasp, grasp.unpack(state, x0 + step))
            minus = chain_poses(grasp, grasp.unpack(state, x0 - step))
            for r, ((R1, p1), (R2, p2)) in enumerate(zip(plus, minus)):
                twist = np.concatenate([(p1 - p2) / (2 * H), log3(R1 @ R2.T) / (2 * H)])
                block = slice(6 * r, 6 * r + 6)
                np.testing.assert_allclose(
                    gk.grasp_transpose[block] @ twist, gk.jacobian[block, j], atol=1e-7
                )


def geometric_state(grasp, q, R_o, p_o):
    """eta from the geometry and each pad's compression from its fingertip's distance."""
    state = make_state(grasp, q, R_o, p_o)
    grasp.robot.update(q)
    dl = []
    for i, contact in enumerate(grasp.contacts):
        foot = p_o + R_o @ contact.surface.point(state.eta[i, :2])
        normal = R_o @ contact.surface.normal(state.eta[i, :2])
        dl.append(contact.rest_length - (grasp.robot.frame_position(contact.tip) - foot) @ normal)
    return state.replace(compression=np.array(dl))


def test_start_grasp_is_consistent(four_contacts):
    """eta from the pose: the object pose through every chain equals it to 1e-10."""
    grasp, _ = four_contacts
    R_o, p_o = rot_z(0.1), np.array([0.01, -0.02, 0.0])
    state = geometric_state(grasp, case_start_configuration(), R_o, p_o)
    surface = case_object()
    for ck in grasp.evaluate(state).contacts:
        np.testing.assert_allclose(ck.position_object, p_o, atol=1e-10)
        assert np.linalg.norm(log3(ck.rotation_object @ R_o.T)) < 1e-10
        assert abs(surface.signed_distance_2d(R_o.T @ (ck.contact_point - p_o))) < 1e-12
    assert np.abs(grasp.object_pose_errors(state)).max() < 1e-10


def test_classification_of_case_study(four_contacts):
    grasp, state = four_contacts
    kind = grasp.classify(state)
    # planar: each finger has 5 chain joints + its free eta vs 3 twist rows: redundant
    assert kind.redundant
    assert kind.finger_redundancy == (3, 3, 4, 4)
    assert not kind.indeterminate
    assert kind.label == "redundant, determinate"


def test_two_fixed_antipodal_contacts_are_determinate(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"))
    state = make_state(grasp, case_start_configuration())
    kind = grasp.classify(state)
    assert not kind.indeterminate
    assert kind.indeterminacy == 0


def test_a_single_sliding_contact_is_indeterminate(planar_robot):
    """One sliding point contact cannot lock the object: motions with the joints locked."""
    grasp = case_grasp(planar_robot, holding=(), sliding=("tip_1",))
    state = make_state(grasp, case_start_configuration())
    kind = grasp.classify(state)
    assert kind.indeterminate
    assert kind.indeterminacy == 2  # slide along the flat and rotate about the contact


def test_residual_gradients_match_finite_differences(four_contacts):
    grasp, state0 = four_contacts
    for state in random_states(grasp, state0, seed=4):
        for scale in (1.0, 0.05):
            g_f, g_m = grasp.residual_gradients(state, scale)
            x0 = grasp.pack(state)
            for j in range(grasp.n):
                step = np.zeros(grasp.n)
                step[j] = H
                ep = grasp.residuals(grasp.unpack(state, x0 + step), scale)
                em = grasp.residuals(grasp.unpack(state, x0 - step), scale)
                fd = (np.array(ep) - np.array(em)) / (2 * H)
                np.testing.assert_allclose(fd, [g_f[j], g_m[j]], atol=1e-8 * max(1, abs(fd).max()))


def test_residual_definition(four_contacts):
    """eps_f = |sum n_i|^2 / 2 and eps_m = |sum c_i x n_i|^2 / 2 (eqs. 22-23)."""
    grasp, state = four_contacts
    gk = grasp.evaluate(state)
    f = sum(ck.normal_object_frame for ck in gk.contacts)
    m = sum(np.cross(ck.point_object_frame, ck.normal_object_frame) for ck in gk.contacts)
    eps_f, eps_m = grasp.residuals(state)
    assert eps_f == pytest.approx(0.5 * f @ f)
    assert eps_m == pytest.approx(0.5 * m @ m)
    assert eps_f > 0.1  # tips 3, 4 on the corner arcs: far from equilibrium


def test_antipodal_pair_has_zero_residuals(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"))
    state = make_state(grasp, case_start_configuration())
    eps_f, eps_m = grasp.residuals(state)
    assert eps_f < 1e-6 and eps_m < 1e-6  # qA is only approximately antipodal


def test_bad_grasp_input(planar_robot):
    surface = Sphere(0.1)
    with pytest.raises(UnknownFrame, match=r"tip_9.*known: tip_1, tip_2, tip_3, tip_4"):
        Grasp(planar_robot, [Contact("tip_9", surface)])
    grasp = Grasp(planar_robot, [Contact("tip_1", surface, ContactType.FIXED)])
    with pytest.raises(InvalidInput, match="one flag per contact"):
        Grasp(planar_robot, grasp.contacts, [True, False])
    bad = SystemState.create(np.zeros(14), np.full((1, 5), np.nan), [0.0])
    with pytest.raises(InvalidInput, match="eta of active contact tip_1"):
        grasp.evaluate(bad)
    with pytest.raises(InvalidInput, match="q must have shape"):
        grasp.evaluate(SystemState.create(np.zeros(3), np.zeros((1, 5)), [0.0]))


def test_pack_unpack_and_integrate_move_the_free_contact_variables(four_contacts):
    grasp, state = four_contacts
    x = grasp.pack(state)
    assert x.shape == (grasp.n,) and grasp.n > grasp.robot.nv  # free contact variables
    delta = np.random.default_rng(2).normal(scale=1e-3, size=grasp.n)
    moved = grasp.integrate(state, delta)
    np.testing.assert_array_equal(grasp.pack(moved), grasp.pack(grasp.unpack(state, x + delta)))
    np.testing.assert_array_equal(grasp.pack(grasp.unpack(state, x)), x)
    for bad in (x[:-1], np.append(x, 0.0), x[None, :]):
        with pytest.raises(InvalidInput, match="shape"):
            grasp.unpack(state, bad)
        with pytest.raises(InvalidInput, match="shape"):
            grasp.integrate(state, bad)
