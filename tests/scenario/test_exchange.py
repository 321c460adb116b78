import numpy as np
import pytest

from wbqp.cli import main
from wbqp.control import Controller
from wbqp.control.phases import smooth_ramp
from wbqp.plants import KinematicPlant
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
from wbqp.summary import format_summary, summarize


@pytest.mark.parametrize("solver", ["hqp", "projection"])
def test_shortened_exchange(solver):
    """Approach and the start of sliding: contacts switch on, nothing is violated."""
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario, solver=solver)
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=0.2, progress=False)
    events = [what for _, what in record.meta["events"]]
    assert "tip_3 touches" in events and "tip_4 touches" in events
    assert "reconfigure" in events
    assert record["contact_active"][-1].all()
    summary = summarize(record)
    assert record["eps_f"][-1] < record["eps_f"][np.argmax(record["contact_active"].all(1))]
    if solver == "projection":
        # no hard rows there (no sliding-speed bound, constraints are costs): the errors and
        # violations are reported, and held to a looser regression bound only
        assert summary.pose_error_m <= 1e-3 and summary.pose_error_rad <= 1e-2
        return
    assert summary.pose_error_m <= 2e-4 and summary.pose_error_rad <= 2e-3
    assert summary.joint_band_margin_rad > 0
    assert summary.finger_distance_margin_m > -1e-4
    assert summary.manipulability_ratio >= 1.0
    assert summary.palm_function >= 0.0
    assert summary.link_clearance_m > 0.0


def test_smooth_ramp():
    assert smooth_ramp(-1.0) == 0.0 and smooth_ramp(2.0) == 1.0
    assert smooth_ramp(0.5) == pytest.approx(0.5)
    h = 1e-6
    assert (smooth_ramp(h) - smooth_ramp(0.0)) / h == pytest.approx(0.0, abs=1e-5)


def test_cli_run_writes_record_and_figures(tmp_path, capsys):
    out = tmp_path / "run.npz"
    figures = tmp_path / "figures"
    assert (
        main(
            [
                "run",
                "object_exchange",
                "--duration",
                "0.02",
                "--quiet",
                "--out",
                str(out),
                "--plots",
                str(figures),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "object_exchange: hqp (proxqp)" in text and "stage-1 tick median" in text
    assert out.is_file()
    assert sorted(p.name for p in figures.glob("*.png")) == [
        "fig5_pose_error.png",
        "fig6_force_error.png",
        "fig7_residuals.png",
        "fig8_manipulability_palm.png",
        "fig9_stack_status.png",
    ]


def test_cli_errors_are_reported(capsys):
    assert main(["run", "object_swap", "--quiet"]) == 2
    assert "UnknownScenario" in capsys.readouterr().err
    assert main(["run", "object_exchange", "--plant", "mujoco", "--quiet"]) == 2
    assert "unknown plant 'mujoco' (known: bullet, kinematic)" in capsys.readouterr().err


def test_cli_lists_scenarios(capsys):
    assert main(["scenarios"]) == 0
    assert "object_exchange_tight" in capsys.readouterr().out


def test_summary_plant_rows_on_the_ideal_plant(recwarn):
    """Object motion and force RMS do not apply to the ideal plant (NaN, printed ``n/a``, not
    a measured 0); wall time is finite. No mean of an empty selection is taken."""
    scenario = load_scenario("object_exchange")
    controller = Controller.from_scenario(scenario)
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=0.02, progress=False)
    summary = summarize(record)
    assert np.isnan([summary.object_motion_m, summary.object_motion_rad, summary.force_rms_n]).all()
    table = dict(line.split("  ", 1) for line in format_summary(summary, "t").splitlines()[2:])
    assert table["object motion (max)"].strip() == "n/a"
    assert table["normal-force error RMS (worst tip)"].strip() == "n/a"
    assert table["worst object pose error"].strip().endswith("rad")  # measured: a value
    assert 0.0 < summary.wall_per_simulated_s < 1e3
    assert record.meta["wall_time"] > 0.0
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_summary_plant_rows_by_formula():
    from wbqp.record import Record

    record = Record({"wall_time": 0.5}, {"task_names": np.array(["a"])})
    for k, (dx, yaw) in enumerate([(0.0, 0.0), (0.003, 0.02), (0.001, -0.01)]):
        record.append(
            t=0.002 * (k + 1),
            object_pose=[dx, 0.0, 0.0, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)],
            force=[2.1, 0.0, 1.0, 0.0], force_ref=[2.0, 0.0, 1.2, 0.0],
            contact_active=[True, False, True, True],
        )  # fmt: skip
    from wbqp.summary import _force_rms, object_motion

    assert _force_rms(record) == pytest.approx(0.2)  # tip 3; 2 inactive, 4 without demand
    assert object_motion(record["object_pose"]) == pytest.approx((0.003, 0.02))
