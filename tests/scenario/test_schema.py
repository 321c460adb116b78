"""The general scenario schema (issue 14, item 3): robot sources, object shapes, contacts and
the phase script; 3-D scenarios on Alex load and validate; the phase supervisor's kinds."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from wbqp._validate import Field, Relation, Table, TableArray
from wbqp.control import Controller
from wbqp.control.build import build_grasp
from wbqp.control.phases import PhaseSupervisor, TrajectoryPhase, smooth_ramp, smooth_ramp_rate
from wbqp.errors import InvalidInput, ScenarioError
from wbqp.model import erd
from wbqp.model.profile import load_profile
from wbqp.model.rotations import rot_x, rot_y, rot_z
from wbqp.model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid
from wbqp.plants import KinematicPlant
from wbqp.scenario import bundled_scenarios, load_scenario, object_surface, rpy_matrix
from wbqp.simulation import simulate

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = bundled_scenarios()["object_exchange"].read_text(encoding="utf-8")
# [gains], [limits] and [projection] of the bundled exchange, as they are
TUNING = BUNDLED[BUNDLED.index("[gains]") : BUNDLED.index("# The phase script")]

HEADER = """
[scenario]
name = "{name}"
description = "a 3-D scenario of the general schema"
duration = {duration}
dt = 0.002
integrator = "euler"

[pads]
rest_length = 0.005
stiffness = 5.0e4
damping = 5.0
"""


def contact(tip: str, kind: str, active: bool, force: float) -> str:
    return (
        f'[[contacts]]\ntip = "{tip}"\ntype = "{kind}"\nactive = {str(active).lower()}\n'
        f"force = {force}\n\n"
    )


HANDS = {
    side: [f"{side.title()}_{finger}_anchor" for finger in ("thumb", "index", "middle")]
    for side in ("left", "right")
}
START_Q = "start_q = [" + ", ".join(["0.0"] * 29) + "]   # checked when the robot is built\n"

SPHERE = (
    HEADER.format(name="alex_sphere_hold", duration=1.0)
    + '\n[robot]\nname = "alex_psyonic_hands"\n'
    + START_Q
    + """
[object]
shape = "sphere"
radius = 0.10
mass = 0.2
position = [0.45, 0.0, 0.30]
orientation = [0.0, 0.0, 0.0]

"""
    + "".join(contact(tip, "fixed", True, 1.0) for tip in HANDS["left"] + HANDS["right"])
    + TUNING
    + '[[phases]]\nkind = "hold"\nduration = 1.0\n'
)
"""ALEX.md section 2: a sphere R = 0.10 m at (0.45, 0, 0.30) held by thumb, index and middle
of both hands."""

HAND_OVER = (
    HEADER.format(name="alex_spheroid_hand_over", duration=4.0)
    + '\n[robot]\nname = "alex_psyonic_hands"\n'
    + START_Q
    + """
[object]
shape = "spheroid"
radius = 0.035
polar_radius = 0.06
mass = 0.1
position = [0.4445, 0.0173, 0.3180]
orientation = [-2.2507, -1.0275, 1.4817]

"""
    + "".join(contact(tip, "fixed", True, 1.0) for tip in HANDS["right"])
    + "".join(contact(tip, "sliding", False, 0.0) for tip in HANDS["left"])
    + TUNING
    + f"""
[[phases]]
kind = "approach"
tips = {HANDS["left"]}
depth = 0.0005
force = 0.05
deadline = 0.5

[[phases]]
kind = "reconfigure"
deadline = 2.0
tolerance = 1e-6

[[phases]]
kind = "ramp"
name = "hand-over"
tips = {HANDS["left"] + HANDS["right"]}
forces = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
duration = 0.5
fix = {HANDS["left"]}
stop_below = 0.01

[[phases]]
kind = "release"
tips = {HANDS["right"]}

[[phases]]
kind = "retreat"
tips = {HANDS["right"]}
offsets = [[0.0, -0.05, 0.0], [0.0, -0.05, 0.0], [0.0, -0.05, 0.0]]
duration = 0.3

[[phases]]
kind = "trajectory"
duration = 1.0
position = [0.40, 0.10, 0.35]
orientation = [-2.2507, -1.0275, 1.4817]
""".replace("'", '"')
)
"""ALEX.md section 6: the right hand gives a prolate spheroid (35 x 35 x 60 mm semi-axes) to
the left one, which then carries it."""


def write(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refused(path: Path, *fragments: str) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


# -- 3-D scenarios: they load and validate --------------------------------------------------


def test_the_alex_sphere_scenario_loads_and_validates(tmp_path):
    scenario = load_scenario(write(tmp_path, SPHERE))
    assert scenario.name == "alex_sphere_hold" and not scenario.planar
    surface = scenario.object_surface()
    assert isinstance(surface, Sphere) and surface.radius == 0.10
    R, p = scenario.object_pose()
    assert np.array_equal(R, np.eye(3)) and p.tolist() == [0.45, 0.0, 0.30]
    tips = [c["tip"] for c in scenario["contacts"]]
    profile = load_profile("alex_psyonic_hands")
    assert (
        len(tips) == 6 and set(tips) <= set(profile.fingertips) and set(tips) <= set(profile.pads)
    )
    assert [p["kind"] for p in scenario["phases"]] == ["hold"]


def test_the_alex_spheroid_hand_over_loads_and_validates(tmp_path):
    scenario = load_scenario(write(tmp_path, HAND_OVER))
    surface = scenario.object_surface()
    assert isinstance(surface, Spheroid) and (surface.radius, surface.polar_radius) == (0.035, 0.06)
    rows = [(0.046, 0.686, -0.726), (0.515, 0.607, 0.606), (0.856, -0.402, -0.325)]
    assert np.abs(scenario.object_pose()[0] - np.array(rows)).max() < 1e-3  # ALEX.md, 3 digits
    kinds = [p["kind"] for p in scenario["phases"]]
    assert kinds == ["approach", "reconfigure", "ramp", "release", "retreat", "trajectory"]
    assert scenario["phases"][2]["name"] == "hand-over" and scenario["phases"][1]["name"] == ""
    # a hand that still holds cannot retreat: the script is checked before any robot exists
    early = HAND_OVER.replace('kind = "release"', 'kind = "hold"\nduration = 0.1', 1)
    early = re.sub(r'(kind = "hold"\nduration = 0.1\n)tips = .*\n', r"\1", early)
    refused(write(tmp_path, early, "early.toml"), "phases[4].tips: 'Right_thumb_anchor' must")


@pytest.mark.skipif(not erd.is_installed(), reason="needs example-robot-data (Alex)")
def test_the_3d_contacts_build_a_spatial_grasp_on_alex(tmp_path):
    scenario = load_scenario(write(tmp_path, HAND_OVER))
    robot = scenario.load_robot(load_collision=False)
    grasp = build_grasp(scenario, robot)
    assert grasp.twist_rows == (0, 1, 2, 3, 4, 5) and grasp.active == (True,) * 3 + (False,) * 3
    assert [c.contact_type.value for c in grasp.contacts] == ["fixed"] * 3 + ["sliding"] * 3
    # the pads are the profile's (not the identity)
    assert not np.allclose(grasp.pad_frames[0].rotation, np.eye(3))


# -- the object: a surface per shape, its pose ----------------------------------------------


@pytest.mark.parametrize(
    ("sizes", "cls", "attributes"),
    [
        (
            {"shape": "rounded_rectangle", "flat_half_x": 0.05, "flat_half_y": 0.02,
             "radius": 0.02, "height": 0.04},
            RoundedRectangle,
            {"flat_half_x": 0.05, "flat_half_y": 0.02, "radius": 0.02, "height": 0.04},
        ),
        ({"shape": "sphere", "radius": 0.1}, Sphere, {"radius": 0.1}),
        (
            {"shape": "spheroid", "radius": 0.035, "polar_radius": 0.06},
            Spheroid,
            {"radius": 0.035, "polar_radius": 0.06},
        ),
        ({"shape": "cylinder", "radius": 0.03, "height": 0.2}, Cylinder, {"height": 0.2}),
        (
            {"shape": "rounded_box", "flat_half_x": 0.02, "flat_half_y": 0.03,
             "flat_half_z": 0.04, "radius": 0.01},
            RoundedBox,
            {"flat_half_z": 0.04, "radius": 0.01},
        ),
    ],
)  # fmt: skip
def test_each_shape_gives_its_surface_and_loads_with_its_own_keys(tmp_path, sizes, cls, attributes):
    surface = object_surface(sizes)
    assert isinstance(surface, cls)
    assert {k: getattr(surface, k) for k in attributes} == attributes
    block = (
        "\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in sizes.items())
        + "\nmass = 0.2\nposition = [0.45, 0.0, 0.30]\norientation = [0.0, 0.0, 0.0]\n"
    )
    text = re.sub(r"\[object\]\n.*?\n\n", "[object]\n" + block + "\n", SPHERE, flags=re.S)
    assert load_scenario(write(tmp_path, text))["object"] == {
        "mass": 0.2, "position": [0.45, 0.0, 0.30], "orientation": [0.0, 0.0, 0.0], **sizes
    }  # fmt: skip


def test_a_shape_without_one_of_its_keys_is_refused_naming_it(tmp_path):
    text = SPHERE.replace('shape = "sphere"', 'shape = "cylinder"')
    refused(write(tmp_path, text), "missing key object.height for shape = 'cylinder'")


def test_rpy_is_the_urdf_convention_and_exactly_rz_when_flat():
    assert np.array_equal(rpy_matrix(0.0, 0.0, 0.3), rot_z(0.3))  # bit for bit: planar files
    r, p, y = 0.3, -0.7, 2.1
    assert np.allclose(rpy_matrix(r, p, y), rot_z(y) @ rot_y(p) @ rot_x(r), atol=1e-15)
    R = rpy_matrix(r, p, y)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-15) and np.isclose(np.linalg.det(R), 1.0)


# -- the arrays of tables --------------------------------------------------------------------


def test_the_arrays_of_tables_must_be_there_and_not_empty(tmp_path):
    no_phases = SPHERE[: SPHERE.index("[[phases]]")]
    refused(write(tmp_path, no_phases), "missing section [[phases]]")
    empty = "contacts = []\n" + re.sub(r"\[\[contacts\]\]\n(.*?\n)*?\n", "", SPHERE)
    refused(write(tmp_path, empty, "empty.toml"), "[[contacts]] must have at least 1 entries")
    table = re.sub(r"\[\[contacts\]\]", "[contacts]", SPHERE, count=1)
    table = re.sub(r"\[\[contacts\]\]\n(.*?\n)*?\n", "", table)
    refused(write(tmp_path, table, "table.toml"), "[[contacts]] must be an array of tables")


def test_table_and_field_declarations_check_themselves():
    with pytest.raises(ValueError, match="tag must be a 'choice' field"):
        Table({"kind": Field("string")}, tag="kind", variants={"a": {}})
    kinds = Table(
        {"kind": Field("choice", choices=("a", "b"))},
        tag="kind",
        variants={"a": {"x": Field("number")}, "b": {"y": Field("vectors", size=2)}},
        relations=(Relation("x > 0", ("x",), lambda x: x > 0, "x is a length"),),
    )
    array = TableArray(kinds, min_items=1, max_items=2)
    assert array.problem("t", [{"kind": "a", "x": 1.0}, {"kind": "b", "y": [[1, 2]]}]) is None
    assert array.problem("t", [{"kind": "b", "x": 1.0}]) == (
        "unknown key t[0].x (known: kind, y) for kind = 'b'"
    )
    assert array.problem("t", [{"kind": "a", "x": -1.0}]) == (
        "t[0]: x > 0 must hold (x is a length), got x = -1.0"
    )
    assert "at most 2" in str(array.problem("t", [{"kind": "a", "x": 1.0}] * 3))
    assert (
        array.problem("t", [{"kind": "b", "y": [[1, 2, 3]]}])
        == "t[0].y[0] must have 2 numbers, got 3"
    )
    tips = Field("strings", nonempty=True)
    assert tips.problem("tips", ["a", "b"]) is None
    assert "non-empty strings (at least one)" in str(tips.problem("tips", []))
    assert "list of strings" in str(tips.problem("tips", "a"))
    assert tips.allowed() == "a list of non-empty strings"


# -- the robot: a name, or a URDF file with a profile ----------------------------------------


def test_a_urdf_and_a_profile_give_the_robot_a_name_gives(tmp_path):
    urdf = ROOT / "robots" / "planar_bimanual" / "planar_bimanual.urdf"
    text = BUNDLED.replace('name = "planar_bimanual"', 'name = ""', 1)
    text = text.replace('urdf = ""', f'urdf = "{urdf}"', 1)
    text = text.replace('profile = ""', 'profile = "planar_bimanual"', 1)
    from_urdf = load_scenario(write(tmp_path, text)).load_robot()
    by_name = load_scenario("object_exchange").load_robot()
    assert from_urdf.nq == by_name.nq == 14
    assert from_urdf.fingertips == by_name.fingertips and from_urdf.palms == by_name.palms
    q = load_scenario("object_exchange").start_q
    assert np.array_equal(from_urdf.frame_position("tip_3", q), by_name.frame_position("tip_3", q))
    # relative to the scenario's folder
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "mine.urdf").write_bytes(urdf.read_bytes())
    relative = text.replace(f'urdf = "{urdf}"', 'urdf = "robots/mine.urdf"')
    assert load_scenario(write(tmp_path, relative, "rel.toml")).load_robot().nq == 14


def test_robot_files_and_names_that_do_not_exist_are_scenario_errors(tmp_path):
    text = BUNDLED.replace('name = "planar_bimanual"', 'name = ""', 1)
    missing = write(tmp_path, text.replace('urdf = ""', 'urdf = "nowhere.urdf"', 1))
    with pytest.raises(ScenarioError, match=r"robot\.urdf = 'nowhere\.urdf': no such file"):
        load_scenario(missing).load_robot()
    profile = write(tmp_path, BUNDLED.replace('profile = ""', 'profile = "p.toml"', 1), "p1.toml")
    with pytest.raises(ScenarioError, match=r"robot\.profile = 'p\.toml': no such file .* bundled"):
        load_scenario(profile).load_robot()
    name = write(
        tmp_path, BUNDLED.replace('name = "planar_bimanual"', 'name = "nobot"', 1), "n.toml"
    )
    with pytest.raises(ScenarioError, match=r"n\.toml: robot\.name = 'nobot': .*planar_bimanual"):
        Controller.from_scenario(name)


def test_a_contact_on_a_frame_that_is_not_a_fingertip_is_refused_when_built(tmp_path):
    text = BUNDLED.replace('tip = "tip_4"', 'tip = "palm_B"')
    text = re.sub(r'"tip_4"\]', '"palm_B"]', text)  # the approach's tips and the ramp's fix
    text = text.replace('"tip_4", "tip_1"', '"palm_B", "tip_1"')  # the ramp's tips
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        Controller.from_scenario(path)
    assert str(info.value) == (
        f"{path}: contacts[3].tip = 'palm_B' is not a fingertip of robot 'planar_bimanual' "
        "(fingertips: tip_1, tip_2, tip_3, tip_4)"
    )


# -- the phase supervisor: each kind ---------------------------------------------------------


def script(tmp_path: Path, phases: str, name: str = "script.toml") -> Path:
    """The bundled exchange with another phase script."""
    head = BUNDLED[: BUNDLED.index("# The phase script")]
    tail = BUNDLED[BUNDLED.index("# Optional sections") :]
    return write(tmp_path, head + phases + "\n" + tail, name)


def test_hold_ramp_release_retreat_act_in_order_at_the_times_they_are_due(tmp_path):
    path = script(
        tmp_path,
        """
[[phases]]
kind = "hold"
duration = 0.1

[[phases]]
kind = "ramp"
tips = ["tip_1", "tip_2"]
forces = [1.0, 0.5]
duration = 0.2

[[phases]]
kind = "release"
name = "let go"
tips = ["tip_1"]

[[phases]]
kind = "retreat"
tips = ["tip_1"]
offsets = [[-0.02, 0.01, 0.0]]
""",
    )
    controller = Controller.from_scenario(path)
    supervisor = controller.phases
    assert isinstance(supervisor, PhaseSupervisor) and supervisor.phase == "hold"
    assert not any(controller.stack.is_enabled(f"fingertip_{t}") for t in ("tip_1", "tip_3"))
    supervisor.update(0.05, controller)
    assert supervisor.phase == "hold" and controller.desired_forces.tolist() == [2.0, 2.0, 0, 0]
    supervisor.update(0.1, controller)  # the hold ends, the ramp starts at s = 0
    assert supervisor.phase == "ramp" and controller.desired_forces.tolist() == [2.0, 2.0, 0, 0]
    supervisor.update(0.2, controller)  # s = 1/2: halfway along 3 s^2 - 2 s^3
    assert controller.desired_forces[:2] == pytest.approx([1.5, 1.25], abs=1e-12)
    q = controller.state.q
    robot = controller.grasp.robot
    supervisor.update(0.3 + 1e-12, controller)  # s = 1: the targets; release, retreat at once
    assert controller.desired_forces.tolist() == [1.0, 0.5, 0.0, 0.0]
    assert controller.grasp.active == (False, True, False, False)
    task = controller.stack.task("fingertip_tip_1")
    assert controller.stack.is_enabled(task.name)
    target = robot.frame_position("tip_1", q) + np.array([-0.02, 0.01, 0.0])
    assert np.array_equal(task.target, target)
    assert supervisor.finished and supervisor.phase == "retreat"
    assert [e.what for e in supervisor.events] == ["hold", "ramp", "let go", "retreat"]
    supervisor.update(0.4, controller)  # finished: nothing changes
    assert len(supervisor.events) == 4
    with pytest.raises(InvalidInput, match="at least one phase"):
        PhaseSupervisor([])


def test_a_reconfiguration_ends_when_the_residuals_converge(tmp_path):
    phases = BUNDLED[BUNDLED.index("# The phase script") : BUNDLED.index("# Optional sections")]
    phases = phases.replace("tolerance = 0.0 ", "tolerance = 0.02 ")  # reached near 1.15 s
    path = script(tmp_path, phases)
    scenario = load_scenario(path)
    controller = Controller.from_scenario(scenario)
    record = simulate(scenario, controller, KinematicPlant(scenario), duration=1.3, progress=False)
    events = dict((what.split(":")[0], t) for t, what in record.meta["events"])
    assert "reconfigure converged" in events and "transfer" in events
    assert events["transfer"] == events["reconfigure converged"] < 2.6  # not the deadline
    t, dt = record["t"], controller.dt
    # the supervisor reads the reference state the record holds at the end of each tick
    at = int(np.flatnonzero(np.isclose(t, events["transfer"]))[0])
    assert record["eps_f"][at] <= 0.02 and record["eps_m"][at] <= 0.02
    assert max(record["eps_f"][at - 1], record["eps_m"][at - 1]) > 0.02
    assert np.isclose(t[at - 1], events["transfer"] - dt)


class _ReferenceOnly:
    """The part of a controller a trajectory phase uses: the object reference."""

    def __init__(self, R, p):
        self.R, self.p, self.v = R, p, np.zeros(6)

    @property
    def state(self):
        return self

    @property
    def object_rotation(self):
        return self.R

    @property
    def object_position(self):
        return self.p

    def set_object_reference(self, R, p, v=None):
        self.R, self.p, self.v = R, p, np.zeros(6) if v is None else v


def test_a_trajectory_reaches_its_pose_and_its_twist_is_the_derivative():
    spec = {
        "kind": "trajectory",
        "duration": 0.8,
        "position": [0.1, -0.2, 0.3],
        "orientation": [0.4, -0.3, 1.2],
    }
    start = (rpy_matrix(0.1, 0.2, -0.5), np.array([0.0, 0.05, 0.1]))
    fake = _ReferenceOnly(*start)
    phase = TrajectoryPhase("move", spec)
    phase.enter(1.0, fake, [])  # type: ignore[arg-type]

    def pose(t):
        phase.tick(t, fake, [])  # type: ignore[arg-type]
        return fake.R.copy(), fake.p.copy(), fake.v.copy()

    h = 1e-6
    for t in (1.0 + 1e-3, 1.2, 1.4, 1.7):
        (R_minus, p_minus, _), (R_plus, p_plus, _) = pose(t - h), pose(t + h)
        R, _, v = pose(t)
        assert v[:3] == pytest.approx((p_plus - p_minus) / (2 * h), abs=1e-7)
        W = (R_plus - R_minus) / (2 * h) @ R.T  # [omega]x, world frame
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        assert v[3:] == pytest.approx(omega, abs=1e-6)
    assert not phase.tick(1.79, fake, [])  # type: ignore[arg-type]
    assert phase.tick(1.8, fake, [])  # type: ignore[arg-type]
    assert np.allclose(fake.R, rpy_matrix(0.4, -0.3, 1.2), atol=1e-14)
    assert fake.p.tolist() == pytest.approx([0.1, -0.2, 0.3], abs=1e-15) and not fake.v.any()
    assert smooth_ramp_rate(0.5) == pytest.approx(
        (smooth_ramp(0.5 + h) - smooth_ramp(0.5 - h)) / (2 * h), abs=1e-8
    )
    assert smooth_ramp_rate(0.0) == smooth_ramp_rate(1.0) == 0.0 and math.isclose(
        smooth_ramp(0.25), 0.15625
    )
