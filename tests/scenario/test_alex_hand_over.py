"""The bundled 3-D scenario ``alex_hand_over`` on the ideal plant (issue 14, item 4).

The paper's exchange in 3-D on ALEX.md section 6's spheroid: the right hand holds, the left
approaches, its tips slide to the six contacts' frictionless equilibrium (never a target),
the load goes over and the right hand releases and opens. The whole run with the hierarchy;
every acceptance quantity of issue 14 asserted at every tick (:mod:`tests.scenario.alex_runs`).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.model import erd
from wbqp.scenario import bundled_scenarios, load_scenario

from . import alex_runs

pytestmark = pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data")

NAME = "alex_hand_over"
RIGHT, LEFT = slice(0, 3), slice(3, 6)  # the scenario's contacts: right tips, then left


def test_the_scenario_is_bundled_on_alex_md_section_6():
    assert NAME in bundled_scenarios()
    scenario = load_scenario(NAME)
    surface = scenario.object_surface()
    assert (surface.radius, surface.polar_radius) == (0.035, 0.060)
    R, p = scenario.object_pose()
    np.testing.assert_allclose(p, [0.4445, 0.0173, 0.3180])
    # ALEX.md's symmetry axis, to its three decimals
    np.testing.assert_allclose(R[:, 2], [-0.726, 0.606, -0.325], atol=1e-3)
    tips = [c["tip"] for c in scenario["contacts"]]
    assert [t.split("_")[0] for t in tips] == ["Right"] * 3 + ["Left"] * 3


@pytest.fixture(scope="module")
def whole_run():
    return alex_runs.run(NAME)


def test_the_whole_run_meets_the_acceptance(whole_run):
    alex_runs.assert_acceptance(whole_run)


def test_the_left_hand_alone_holds_at_the_end(whole_run):
    active = whole_run.record["contact_active"]
    assert active[0, RIGHT].all() and not active[0, LEFT].any()
    assert active[-1, LEFT].all() and not active[-1, RIGHT].any()
    forces = whole_run.record["force_ref"][-1]
    np.testing.assert_allclose(forces[LEFT], [7.3, 0.3, 4.7])  # the transfer's


def test_the_six_contacts_reach_the_planar_thresholds(whole_run):
    record = whole_run.record
    six = record["contact_active"].all(axis=1)
    assert six.any()
    assert record["eps_f"][six].min() <= 5e-9 and record["eps_m"][six].min() <= 5e-11
    # the reconfiguration converged (tolerance 5e-11) before its deadline
    events = [what for _, what in record.meta["events"]]
    assert any(e.startswith("reconfigure converged") for e in events)
    assert events.index("transfer") > events.index("reconfigure")
