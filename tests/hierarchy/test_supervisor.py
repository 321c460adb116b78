import numpy as np
import pytest

from wbqp.errors import InvalidInput, UnknownTask
from wbqp.hierarchy import AugmentedProjection, SupervisedTask, TaskSequencer


class Scenario:
    """3 joints. Main: q0 -> 0. 'reach': q1 -> 1. 'hold': q2 -> 0.5.

    Cost: a wall at q1 = limit, C = 100 max(0, q1 - limit)^2; the wall sits at 0.4 until
    t = 1 s (so 'reach' must be removed), then moves to 3 (so it can come back).
    """

    def __init__(self):
        self.limit = 0.4

    def cost(self, q):
        return 100.0 * max(0.0, q[1] - self.limit) ** 2

    def gradient(self, q):
        return np.array([0.0, 200.0 * max(0.0, q[1] - self.limit), 0.0])


def make_sequencer(scn, dt, mu=10.0):
    tasks = [
        SupervisedTask("reach", lambda q: np.array([[0.0, 1.0, 0.0]]), lambda q: 1.0 - q[1:2], 5.0),
        SupervisedTask("hold", lambda q: np.array([[0.0, 0.0, 1.0]]), lambda q: 0.5 - q[2:3], 5.0),
    ]
    return TaskSequencer(
        lambda q: np.array([[1.0, 0.0, 0.0]]),
        lambda q: -5.0 * q[:1],
        tasks,
        scn.cost,
        scn.gradient,
        dt=dt,
        C_bar=0.5,
        C_low=0.1,
        mu=mu,
        k_grad=1.0,
    )


def run(dt=0.01, mu=10.0, duration=3.0):
    scn = Scenario()
    seq = make_sequencer(scn, dt, mu)
    q = np.array([0.3, 0.0, 0.0])
    log = []
    for k in range(round(duration / dt)):
        t = k * dt
        if t >= 1.0:
            scn.limit = 3.0
        step = seq.step(q, t)
        log.append((t, q.copy(), step))
        q = q + dt * step.x
    return seq, log, q


def test_scripted_scenario_removes_then_reinserts_the_blocking_task():
    seq, log, q = run()
    events = [(e.task, e.action) for e in seq.events]
    assert events == [("reach", "removed"), ("reach", "inserted")]
    removed, inserted = seq.events
    assert removed.time < 1.0 <= inserted.time
    assert removed.cost >= 0.5  # eq. 17 triggered it
    assert inserted.cost <= 0.1  # eq. 19 allowed it
    # While removed, the wall holds q1 near 0.4; after re-insertion q1 reaches its goal.
    q_at_1s = next(entry[1] for entry in log if entry[0] >= 0.99)
    assert q_at_1s[1] < 0.5
    assert q[1] == pytest.approx(1.0, abs=2e-2)
    assert q[2] == pytest.approx(0.5, abs=1e-2)  # 'hold' never removed
    assert abs(q[0]) < 1e-3  # main task
    assert seq.active == ("reach", "hold")


@pytest.mark.parametrize(("dt", "mu"), [(0.01, 10.0), (0.002, 30.0)])
def test_rho_never_jumps_more_than_mu_dt(dt, mu):
    _, log, _ = run(dt=dt, mu=mu)
    rho = np.array([entry[2].rho["reach"] for entry in log])
    assert rho.min() < 0.5 and rho[-1] > 0.9  # it really faded out and back in
    assert np.max(np.abs(np.diff(rho))) <= mu * dt + 1e-12


def test_gain_restarts_from_its_current_value():
    scn = Scenario()
    seq = make_sequencer(scn, 0.01)
    gain = seq._gains["reach"]
    gain.switch(0.0, seq.mu, active=False)
    at = gain.value(0.05, seq.mu)
    assert at == pytest.approx(np.exp(-0.5))
    gain.switch(0.05, seq.mu, active=True)
    assert gain.value(0.05, seq.mu) == pytest.approx(at)  # no jump at the switch
    assert gain.value(0.15, seq.mu) == pytest.approx(1 - (1 - at) * np.exp(-1.0))


def test_parameters_are_validated_and_exposed():
    scn = Scenario()
    seq = make_sequencer(scn, 0.01)
    assert (seq.C_bar, seq.C_low, seq.mu) == (0.5, 0.1, 10.0)
    assert isinstance(seq.projection, AugmentedProjection)
    with pytest.raises(UnknownTask):
        seq.rho("nope")
    with pytest.raises(InvalidInput):
        TaskSequencer(lambda q: q, lambda q: q, [], scn.cost, scn.gradient, C_bar=0.1, C_low=1.0)
    with pytest.raises(InvalidInput):
        TaskSequencer(lambda q: q, lambda q: q, [], scn.cost, scn.gradient, mu=0.0)
