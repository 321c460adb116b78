"""The object exchange end to end with the hierarchy (issue acceptance), full duration."""

import numpy as np
import pytest

from wbqp.control import Controller
from wbqp.plants import KinematicPlant
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate


@pytest.fixture(scope="module", params=["object_exchange", "object_exchange_tight"])
def run(request):
    scenario = load_scenario(request.param)
    controller = Controller.from_scenario(scenario, solver="hqp")
    return scenario, simulate(scenario, controller, KinematicPlant(scenario), progress=False)


def test_exchange_completes_with_force_closure(run):
    _, record = run
    active = record["contact_active"]
    every = active.all(axis=1)
    assert every.any()  # all four contacts active at some point
    np.testing.assert_array_equal(active[-1], [False, False, True, True])
    assert record["eps_f"][every].min() <= 5e-9
    assert record["eps_m"][every].min() <= 5e-11


def test_constraints_hold_at_every_tick(run):
    scenario, record = run
    lim = scenario["limits"]
    late = record["t"] >= 0.3  # the tight scenario starts outside some of its constraints
    pose = record["pose_error"]
    assert np.nanmax(pose[:, :, 0]) <= 2e-4
    assert np.nanmax(pose[:, :, 1]) <= 2e-3
    band = record["joint_band_margin"]
    d = record["finger_distance_min"]
    w = record["manipulability"]
    if scenario.name == "object_exchange":
        late[:] = True
    assert band[late].min() >= 0.0
    assert d[late].min() >= lim["finger_safety_distance"] - 1e-4
    assert w[late].min() >= lim["manipulability_threshold_m2"]
    assert record["palm_sigma"].min() >= 0.0  # palms outside S
    assert record["link_clearance_min"].min() > 0.0  # finger links outside the object
    # constraints violated at the start are restored and their violation never grows
    distance_violation = np.maximum(lim["finger_safety_distance"] - d, 0.0)
    w_violation = np.maximum(lim["manipulability_threshold_m2"] - w, 0.0).max(axis=1)
    band_violation = np.maximum(-band, 0.0)
    for violation in (distance_violation, w_violation, band_violation):
        assert np.all(np.diff(violation) <= 1e-7)
