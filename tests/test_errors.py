"""Bad input raises a typed error from coopctrl.errors whose message names the value."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import STIFFNESS, Contact, make_system

from coopctrl import errors
from coopctrl.arms import ARMS
from coopctrl.errors import (
    CoopCtrlError,
    DimensionError,
    DivergenceError,
    FrameNotFoundError,
    GainError,
    ModelError,
    ParameterError,
    ReachabilityError,
    RobotNotFoundError,
    SingularityError,
    StateError,
    UrdfError,
    require_nonnegative,
    require_positive,
)
from coopctrl.kinematics import solve_ik
from coopctrl.model import as_se3, build_system, invert_jacobian
from coopctrl.parameters import ParameterSet, set_parameters
from coopctrl.plant import Measurement, SimulatedPlant, check_measurement
from coopctrl.robots import load_model, resolve, shipped_urdf
from coopctrl.taskspace import task_space

ZERO3 = np.zeros(3)
BROKEN_URDFS = {
    "unclosed": '<robot name="broken"><link name="a">',
    "no-limits": (
        '<robot name="broken"><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/></joint></robot>'
    ),
    "empty": "",
    "not-xml": "this is not a robot",
}


def test_every_error_derives_from_the_base() -> None:
    for value in vars(errors).values():
        if isinstance(value, type) and issubclass(value, Exception):
            assert issubclass(value, CoopCtrlError), value


@pytest.mark.parametrize("text", BROKEN_URDFS.values(), ids=BROKEN_URDFS.keys())
def test_urdf_that_does_not_parse(tmp_path: Path, text: str) -> None:
    path = tmp_path / "broken.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError, match=r"broken\.urdf' does not parse"):
        build_system(leader=path)


@pytest.mark.parametrize(
    ("pattern", "replacement", "reason"),
    [
        (r'izz="[^"]*"', 'izz="nan"', "inertia element izz is not a valid double"),
        (r'izz="[^"]*"', 'izz="abc"', "inertia element izz is not a valid double"),
        (r'<mass value="[^"]*"', '<mass value="nan"', r"mass \[nan\] is not a float"),
    ],
)
def test_urdf_whose_inertial_the_parser_drops(tmp_path, pattern, replacement, reason) -> None:
    # urdfdom drops an inertial element it cannot read and parses on: Pinocchio took the
    # link as massless (mass 0 kg, or a zero inertia) and the run went on (a user's trial).
    text = re.sub(pattern, replacement, shipped_urdf("planar_3dof").read_text(), count=1)
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError, match=rf"arm\.urdf' has an inertial element .*{reason}"):
        build_system(leader=path)


def test_missing_urdf_file(tmp_path: Path) -> None:
    path = tmp_path / "missing.urdf"
    with pytest.raises(UrdfError, match=r"missing\.urdf' does not exist"):
        build_system(follower=path)


@pytest.mark.parametrize(
    ("option", "model"),
    [
        ("grasp_frame", "object"),
        ("contact_frame", "object"),
        ("object_frame", "object"),
        ("leader_tool", "leader"),
        ("follower_tool", "follower"),
    ],
)
def test_frame_that_does_not_exist_lists_the_frames(option: str, model: str) -> None:
    with pytest.raises(FrameNotFoundError, match="frame 'nope' does not exist") as caught:
        build_system(**{option: "nope"})
    message = str(caught.value)
    assert model in message
    expected = ("grasp", "contact") if model == "object" else ("link1", "tool")
    for frame in expected:
        assert frame in message.split("frames:")[1]
    assert caught.value.frame == "nope"
    assert f"pass {option}=..." in message  # which option names the frame
    if option != "object_frame":  # the one frame a scenario cannot name
        assert f"scenario key system.{option}" in message


def test_arm_with_fewer_joints_than_the_task_space() -> None:
    with pytest.raises(
        DimensionError, match=r"leader arm 'planar_3dof' has 3 DOF.*spatial.*at least 6"
    ):
        build_system(follower="ur5", task="spatial")


@pytest.mark.parametrize("spec", ["no_such_robot", "pandas"])
def test_unknown_robot_name(spec: str) -> None:
    with pytest.raises(RobotNotFoundError, match=f"robot '{spec}'"):
        build_system(leader=spec)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_example_robot_data_names_resolve_to_urdf_files(name: str) -> None:
    description = resolve(name)
    assert description.urdf_path.is_file()
    assert description.urdf_path.suffix == ".urdf"
    model = load_model(description)
    assert model.nv > 0
    assert model.existFrame(description.tool_frame)


def test_unknown_task_space() -> None:
    with pytest.raises(ModelError, match="'spherical'"):
        task_space("spherical")


def test_bad_placement_shape() -> None:
    with pytest.raises(DimensionError, match=r"\(2,\)"):
        as_se3([1.0, 2.0])


def _plant(contact: Contact, **overrides) -> SimulatedPlant:
    options = {
        "system": make_system(),
        "stiffness": STIFFNESS,
        "q_leader": contact.q_leader,
        "q_follower": contact.q_follower,
    }
    options.update(overrides)
    return SimulatedPlant(**options)


@pytest.mark.parametrize(
    "stiffness",
    [[2e3, 0.0, 2e2], [2e3, 2e3, -5.0], [np.nan, 2e3, 2e2], [np.inf, 2e3, 2e2]],
    ids=["zero", "negative", "nan", "inf"],
)
def test_non_positive_sensor_stiffness(contact: Contact, stiffness: list[float]) -> None:
    with pytest.raises(GainError, match="K_pp") as caught:
        _plant(contact, stiffness=stiffness)
    assert str(np.asarray(stiffness, dtype=float).tolist()) in str(caught.value)


def test_sensor_stiffness_of_the_wrong_size(contact: Contact) -> None:
    with pytest.raises(DimensionError, match="3 diagonal entries, got 2"):
        _plant(contact, stiffness=[2e3, 2e3])


def test_zero_substeps(contact: Contact) -> None:
    with pytest.raises(GainError, match="substeps must be >= 1, got 0"):
        _plant(contact, substeps=0)


@pytest.mark.parametrize("field", ["q_leader", "q_follower", "v_leader", "v_follower"])
def test_nan_in_the_state(contact: Contact, field: str) -> None:
    value = np.array([0.1, np.nan, 0.2])
    with pytest.raises(StateError, match="NaN"):
        _plant(contact, **{field: value})


def test_state_of_the_wrong_shape(contact: Contact) -> None:
    with pytest.raises(StateError, match=r"shape \(3,\), got \(4,\)"):
        _plant(contact, q_leader=np.zeros(4))


def test_nan_in_a_measurement(contact: Contact) -> None:
    measurement = _plant(contact).measure()
    bad = Measurement(**{**vars(measurement), "wrench_rate": np.array([0.0, np.inf, 0.0])})
    check_measurement(measurement)
    with pytest.raises(StateError, match="wrench_rate"):
        check_measurement(bad)


def test_non_finite_torques_diverge(contact: Contact) -> None:
    plant = _plant(contact)
    with pytest.raises(DivergenceError, match="non-finite torques"):
        plant.step(np.array([0.0, np.nan, 0.0]), np.zeros(3), 1e-3)


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("object.weight", "kind 'weight'"),
        ("leader.link9.mass", "no body 'link9'"),
        ("arm.link1.mass", "'arm.link1.mass'"),
        ("mass", "'mass'"),
    ],
)
def test_bad_parameter_name(name: str, fragment: str) -> None:
    system = make_system()
    with pytest.raises(ParameterError, match=re.escape(fragment)):
        ParameterSet(system, [name])
    with pytest.raises(ParameterError, match=re.escape(fragment)):
        set_parameters(system, {name: 1.0})


def test_repeated_parameter_names() -> None:
    with pytest.raises(ParameterError, match="repeat"):
        ParameterSet(make_system(), ["object.mass", "object.mass"])


@pytest.mark.parametrize("value", [0.0, -3.0, np.nan])
def test_bad_parameter_value(value: float) -> None:
    system = make_system()
    with pytest.raises(ParameterError, match=r"'object\.mass' = "):
        set_parameters(system, {"object.mass": value})
    assert system.leader.bodies["object"].inertia.mass == pytest.approx(20.0)


def test_singular_jacobian() -> None:
    system = make_system()
    # Stretched out, the planar arm cannot move its tool along the arm.
    with pytest.raises(SingularityError, match="smallest singular value"):
        _, J, _ = system.frame_kinematics("leader", system.leader.tool_frame_id, ZERO3, ZERO3)
        invert_jacobian(J, "leader tool")


def test_unreachable_pose() -> None:
    system = make_system()
    target = np.array([10.0, 0.0, 0.0])
    with pytest.raises(ReachabilityError, match=r"\[10.0, 0.0, 0.0\]"):
        solve_ik(system, "leader", system.leader.tool_frame_id, target, np.array([0.1, 0.2, 0.3]))


def test_unknown_arm_role() -> None:
    with pytest.raises(ModelError, match="'middle'"):
        make_system().arm("middle")


@pytest.mark.parametrize("value", [0.0, -1.0, np.inf, np.nan])
def test_require_positive(value: float) -> None:
    with pytest.raises(GainError, match=r"robust term: eps must be a finite number > 0") as caught:
        require_positive("eps", value, owner="robust term")
    assert str(caught.value).endswith(f"got {float(value)!r}")


@pytest.mark.parametrize("value", [-1.0, np.inf, np.nan])
def test_require_nonnegative(value: float) -> None:
    with pytest.raises(GainError, match=r"b1 must be a finite number >= 0") as caught:
        require_nonnegative("b1", value)
    assert str(caught.value).endswith(f"got {float(value)!r}")
    assert require_nonnegative("b1", 0.0) == 0.0


def test_object_frame_clash_with_the_leader() -> None:
    # Carrying a copy of the planar arm as the "object" clashes with the leader's frames.
    with pytest.raises(ModelError, match="share frame names"):
        build_system(
            object_="planar_3dof", grasp_frame="tool", contact_frame="tool", object_frame="link3"
        )
