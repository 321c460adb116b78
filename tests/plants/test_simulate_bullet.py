"""simulate with a failing plant, and ``wbqp run --plant bullet`` (issue 6)."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.control.force import GraspForcePlanner
from wbqp.errors import InvalidInput, ObjectLost, SimulationDiverged, SolverFailure
from wbqp.plants import KinematicPlant
from wbqp.plants.bullet import BulletPlant, bullet_options, make_plant
from wbqp.record import Record
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
from wbqp.summary import object_motion


class DivergingPlant(KinematicPlant):
    """The ideal plant, but its ``apply`` raises at a scripted tick (1-based)."""

    def __init__(self, scenario, at_tick, error=SimulationDiverged):
        super().__init__(scenario)
        self.at_tick, self.error, self.ticks = at_tick, error, 0

    def apply(self, command):
        self.ticks += 1
        if self.ticks == self.at_tick:
            raise self.error(f"scripted divergence at tick {self.ticks}")
        super().apply(command)


def test_simulate_stops_cleanly_and_keeps_the_record_up_to_the_last_good_tick(scenario, tmp_path):
    controller = Controller.from_scenario(scenario)
    dt = controller.dt
    plant = DivergingPlant(scenario, at_tick=6)
    seen = []
    record = simulate(scenario, controller, plant, 0.04, progress=False, on_record=seen.append)
    assert len(record) == 5 == len(seen)
    assert record["t"][-1] == pytest.approx(5 * dt)
    error = record.meta["error"]
    assert error["type"] == "SimulationDiverged" and "tick 6" in error["message"]
    assert error["time"] == pytest.approx(6 * dt)
    assert "events" in record.meta and "solver_events" in record.meta
    # the partial record round-trips through a file with its error
    loaded = Record.load(record.save(tmp_path / "partial.npz"))
    assert len(loaded) == 5 and loaded.meta["error"] == error
    # a run without failure has no error entry
    clean = simulate(scenario, Controller.from_scenario(scenario), KinematicPlant(scenario),
                     0.01, progress=False)  # fmt: skip
    assert "error" not in clean.meta and len(clean) == 5


def test_a_measurement_hook_failure_keeps_the_rejected_tick_in_the_record(scenario):
    controller = Controller.from_scenario(scenario)
    seen = []

    def hook(measured, ctrl):
        seen.append(measured.object_position.copy())
        if len(seen) == 4:
            raise ObjectLost("scripted loss at tick 4")

    record = simulate(scenario, controller, KinematicPlant(scenario), 0.04, progress=False,
                      on_measurement=hook)  # fmt: skip
    assert len(record) == 4 == len(seen)  # the row of the rejected measurement is kept
    np.testing.assert_array_equal(record["object_pose"][-1, :3], seen[-1])
    error = record.meta["error"]
    assert error["type"] == "ObjectLost" and error["time"] == pytest.approx(4 * controller.dt)


def test_simulate_failure_at_the_first_tick_gives_an_empty_record(scenario):
    controller = Controller.from_scenario(scenario)
    record = simulate(scenario, controller, DivergingPlant(scenario, 1), 0.01, progress=False)
    assert len(record) == 0 and record.meta["error"]["type"] == "SimulationDiverged"


def test_controller_errors_still_propagate(scenario):
    controller = Controller.from_scenario(scenario)

    def fail(t, ctrl):
        if t > 0.005:
            raise SolverFailure("scripted")

    with pytest.raises(SolverFailure):
        simulate(scenario, controller, KinematicPlant(scenario), 0.02, on_tick=fail,
                 progress=False)  # fmt: skip


def test_cli_reports_a_plant_failure_with_status_2(monkeypatch, tmp_path, capsys):
    import wbqp.plants as plants

    def diverging(name, scenario, **options):
        return DivergingPlant(scenario, at_tick=4)

    monkeypatch.setattr(plants, "make_plant", diverging)
    out = tmp_path / "run.npz"
    code = main(["run", "object_exchange", "--duration", "0.02", "--quiet", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    assert "stage-1 tick median" in captured.out  # the summary of the partial run
    assert "SimulationDiverged at t = 0.0080 s" in captured.err
    assert "record kept up to t = 0.0060 s" in captured.err
    assert len(Record.load(out)) == 3


def test_bullet_options_come_from_the_scenario(scenario):
    options = bullet_options(scenario)
    assert options["substeps"] == 5 and options["friction"] == (0.5, 0.5, 0.0, 0.0)
    assert options["integration"] == "implicit"
    assert options["friction_velocity"] == 5e-3
    assert options["gains"] == options["gains"].__class__()  # the scenario lists the defaults
    assert options["grasp_force_planner"] is None
    data = scenario.copied_data()
    data["bullet"].update(substeps=4, friction_holding=0.8, grasp_force_planner=True)
    data["force_control"]["integral"] = 10.0
    changed = bullet_options(type(scenario)(scenario.name, scenario.path, data))
    assert changed["substeps"] == 4 and changed["friction"] == (0.8, 0.8, 0.0, 0.0)
    assert changed["gains"].integral == 10.0 and changed["grasp_force_planner"] is not None
    # a scenario built by hand without the optional sections takes the defaults
    bare = {k: v for k, v in data.items() if k not in ("bullet", "force_control")}
    assert bullet_options(type(scenario)(scenario.name, scenario.path, bare)) == options


def test_make_plant_bullet_follows_the_scenario_and_the_grasp(scenario):
    controller = Controller.from_scenario(scenario)
    with make_plant("bullet", scenario, substeps=4) as plant:
        assert isinstance(plant, BulletPlant) and plant.substeps == 4
        plant.reset(controller.state.q)
        plant.sync(controller)  # tips 1, 2 fixed and active, 3, 4 sliding
        assert plant.pads.friction == (0.5, 0.5, 0.0, 0.0)
        assert plant.stage2.holding.tolist() == [True, True, False, False]


def test_bullet_exchange_start_with_the_planner(scenario):
    """A short exchange on PyBullet: the planner sets tips 1, 2 from the sensed forces."""
    scenario = scenario.for_plant("bullet")
    controller = Controller.from_scenario(scenario)
    options = bullet_options(scenario)
    options["grasp_force_planner"] = GraspForcePlanner()
    with BulletPlant(scenario, **options) as plant:
        plant.reset(controller.state.q)
        planned: list[np.ndarray] = []
        commanded: list[np.ndarray] = []  # stage 1's forces
        record = simulate(
            scenario, controller, plant, 0.06, progress=False,
            on_record=lambda row: planned.append(plant.planned_forces.copy()),
            on_command=lambda command: commanded.append(command.forces.copy()),
        )  # fmt: skip
        assert "error" not in record.meta and len(record) == 6
        assert record.meta["plant"] == "bullet"
        # the record's desired forces are the planner's, which stage 2 was given
        np.testing.assert_array_equal(record["force_ref"], np.array(planned))
        # tips 1, 2 hold, 3, 4 touch: the planned forces differ from the command's only
        # on the holding tips, and stay above f_min
        assert record["contact_active"][-1].all()
        planner = plant.planner
        assert planner is not None
        assert np.all(np.array(planned)[:, :2] >= planner.min_force)
        # tip 4 starts pressed in: the planner uses its trust region on the first tick
        assert np.abs(planned[0][:2] - commanded[0][:2]).max() > 0.4
        assert np.allclose(plant.planned_forces[2:], commanded[-1][2:])
        # the sensed forces are the plant's, not the references
        assert not np.allclose(record["force"], record["force_ref"])


@pytest.mark.parametrize("solver", ["hqp", "projection"])
def test_cli_run_on_bullet(solver, tmp_path, capsys):
    out = tmp_path / "bullet.npz"
    code = main(["run", "object_exchange", "--plant", "bullet", "--solver", solver,
                 "--duration", "0.04", "--quiet", "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0
    assert f"object_exchange: {solver}" in text and "on bullet" in text
    record = Record.load(out)
    assert record.meta["plant"] == "bullet" and len(record) == 4  # stage 1 every 10 ms
    assert record.meta["dt"] == 0.01 and record.meta["parameters"]["scenario"]["dt"] == 0.01
    controller = Controller.from_scenario("object_exchange", solver=solver)
    # the plant started at the controller's exact start (not start_q): the first measured
    # q is within one tick of motion of it
    assert np.abs(record["q"][0] - controller.state.q).max() < 5e-3
    assert np.abs(controller.state.q - load_scenario("object_exchange").start_q).max() > 1e-4
    assert record["object_pose"].shape == (4, 7)


@pytest.mark.parametrize("solver", ["hqp", "projection"])
def test_bullet_exchange_acceptance(scenario, solver):
    """The whole exchange on PyBullet, as ``wbqp run --plant bullet --solver S`` runs it."""
    from wbqp.control.object_feedback import object_feedback_from_scenario

    scenario = scenario.for_plant("bullet")  # stage 1 every 10 ms, stage 2 every 2 ms
    assert scenario.dt == 0.01
    controller = Controller.from_scenario(scenario, solver=solver)
    with make_plant("bullet", scenario) as plant:
        assert plant.dt == 0.01 and plant.time_step == pytest.approx(0.002)
        plant.reset(controller.state.q)
        feedback = object_feedback_from_scenario(scenario, controller)
        record = simulate(scenario, controller, plant, progress=False, on_measurement=feedback)
    assert "error" not in record.meta
    active = record["contact_active"]
    assert active.all(axis=1).any() and active[-1].tolist() == [False, False, True, True]
    # tips 3, 4 hold the object at the end
    assert (record["force"][-1, 2:] > 1.0).all()
    four = active.all(axis=1) & (record["t"] > 0.2)
    error = record["force"][four, :2] - record["force_ref"][four, :2]
    assert np.sqrt(np.mean(error**2, axis=0)).max() <= 0.1  # measured: 0.0035 N
    distance, yaw = object_motion(record["object_pose"])
    assert distance < 2e-3 and yaw < 0.02  # measured: 0.19-0.26 mm, 0.0017 rad


# ------------------------------------------------------------------------- stage-1 rate


def test_for_plant_sets_stage_1_period_on_bullet_only(scenario):
    bullet = scenario.for_plant("bullet")
    assert bullet.dt == scenario["bullet"]["stage1_period"] == 0.01
    assert scenario.dt == 0.002 and bullet["bullet"] == scenario["bullet"]
    assert scenario.for_plant("kinematic") is scenario
    assert bullet.for_plant("bullet") is bullet  # idempotent
    data = scenario.copied_data()
    data["bullet"]["stage1_period"] = 0.0  # stage 1 every dt, as on the ideal plant
    every_dt = type(scenario)(scenario.name, scenario.path, data)
    assert every_dt.for_plant("bullet") is every_dt
    # a scenario built without the optional sections takes their defaults, as bullet_options
    bare = {k: v for k, v in data.items() if k not in ("bullet", "force_control")}
    assert type(scenario)(scenario.name, scenario.path, bare).for_plant("bullet").dt == 0.01


def test_simulate_refuses_a_controller_at_another_rate(scenario):
    controller = Controller.from_scenario(scenario)  # 2 ms, not the bullet plant's 10 ms
    with make_plant("bullet", scenario) as plant:
        with pytest.raises(InvalidInput, match=r"tick is 10 ms.*dt 2 ms.*for_plant\('bullet'\)"):
            simulate(scenario, controller, plant, 0.02, progress=False)


def test_stage_2_interpolates_q_d_over_the_tick(scenario, monkeypatch):
    """Each of the tick's steps tracks q_d on the line from the last command's to this one."""
    controller = Controller.from_scenario(scenario)
    with BulletPlant(scenario, substeps=4) as plant:
        plant.reset(controller.state.q)
        seen: list[np.ndarray] = []
        law = plant.controller._law

        def spy(q_ref, *args, **kwargs):
            seen.append(np.array(q_ref))
            return law(q_ref, *args, **kwargs)

        monkeypatch.setattr(plant.controller, "_law", spy)
        start = controller.state.q.copy()
        first = controller.step()
        plant.apply(first)
        assert len(seen) == 4
        for j, q in enumerate(seen, start=1):
            assert np.allclose(q, start + j / 4 * (first.q - start), atol=1e-15)
        assert np.array_equal(seen[-1], first.q)  # the tick ends on the command
        second = controller.step()
        plant.apply(second)
        assert np.allclose(seen[4], first.q + (second.q - first.q) / 4, atol=1e-15)


def test_bullet_exchange_with_the_grasp_force_planner(scenario):
    """The whole exchange with the planner choosing the holding tips' forces."""
    from wbqp.control.object_feedback import object_feedback_from_scenario

    scenario = scenario.for_plant("bullet")
    controller = Controller.from_scenario(scenario)
    with make_plant("bullet", scenario, grasp_force_planner=GraspForcePlanner()) as plant:
        plant.reset(controller.state.q)
        commanded: list[np.ndarray] = []  # stage 1's forces
        record = simulate(
            scenario, controller, plant, progress=False,
            on_command=lambda command: commanded.append(command.forces.copy()),
            on_measurement=object_feedback_from_scenario(scenario, controller),
        )  # fmt: skip
    assert "error" not in record.meta
    assert record["contact_active"][-1].tolist() == [False, False, True, True]
    demand = record["force_ref"]  # the planner's forces, which stage 2 was given
    assert np.abs(demand - np.array(commanded)).max() > 0.4  # the planner changes forces
    # and stage 2 follows its demands (measured: 0.012 N RMS)
    four = record["contact_active"].all(axis=1) & (record["t"] > 0.2)
    error = record["force"][four, :2] - demand[four, :2]
    assert np.sqrt(np.mean(error**2, axis=0)).max() < 0.05
    distance, yaw = object_motion(record["object_pose"])
    assert distance < 2e-3 and yaw < 0.02  # measured: 1.06 mm, 0.0077 rad
