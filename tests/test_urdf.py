"""Invariants of the shipped URDFs: they load, and they are the paper's Table 1.

Values are read back with Pinocchio and with an XML parser and compared with the numbers
of the paper (section 6, Table 1), never with numbers taken from coopctrl.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import URDF_DIR

from coopctrl.robots import resolve

TOL = 1e-12  # exact values written in the URDF
ANGLE_TOL = 1e-6  # the URDFs write pi with 15 digits

URDF_FILES = sorted(URDF_DIR.glob("*.urdf"))
PLANAR = URDF_DIR / "planar_3dof.urdf"
OBJECT = URDF_DIR / "object.urdf"

# Table 1 of the paper: length [m], mass [kg], moment of inertia about the centre [kg m^2].
TABLE_1 = {
    "link1": (1.0, 2.0, 0.2),
    "link2": (1.0, 2.0, 0.2),
    "link3": (0.5, 1.0, 0.1),
}
OBJECT_LENGTH = 0.134  # [m]
OBJECT_MASS = 20.0  # [kg]
OBJECT_IZZ = 3.0  # [kg m^2]


def test_urdf_folder_holds_the_paper_models() -> None:
    assert {path.name for path in URDF_FILES} >= {"planar_3dof.urdf", "object.urdf"}


@pytest.mark.parametrize("path", URDF_FILES, ids=lambda path: path.stem)
def test_every_urdf_loads_with_its_visuals(path: Path) -> None:
    model = pin.buildModelFromUrdf(str(path))
    geometry = pin.buildGeomFromUrdf(
        model, str(path), pin.GeometryType.VISUAL, package_dirs=[str(URDF_DIR)]
    )
    assert model.nframes > 1
    assert geometry.ngeoms > 0


@pytest.mark.parametrize("path", URDF_FILES, ids=lambda path: path.stem)
def test_every_urdf_resolves_by_shipped_name(path: Path) -> None:
    description = resolve(path.stem)
    assert description.urdf_path.samefile(path)


def _planar_model() -> tuple[pin.Model, pin.Data]:
    model = pin.buildModelFromUrdf(str(PLANAR))
    return model, model.createData()


def test_planar_arm_has_three_revolute_z_joints() -> None:
    model, _ = _planar_model()
    assert (model.nq, model.nv) == (3, 3)
    for name in ("joint1", "joint2", "joint3"):
        assert model.joints[model.getJointId(name)].shortname() == "JointModelRZ"


@pytest.mark.parametrize("link", sorted(TABLE_1))
def test_planar_arm_link_inertia_is_table_1(link: str) -> None:
    length, mass, izz = TABLE_1[link]
    model, _ = _planar_model()
    joint = model.frames[model.getFrameId(link)].parentJoint
    inertia = model.inertias[joint]
    assert inertia.mass == pytest.approx(mass, abs=TOL)
    # Point mass at the link's centre: the centre of mass is halfway along the link's x axis.
    np.testing.assert_allclose(inertia.lever, [length / 2, 0.0, 0.0], atol=TOL)
    # Pinocchio stores the rotational inertia about the centre of mass.
    assert inertia.inertia[2, 2] == pytest.approx(izz, abs=TOL)
    np.testing.assert_allclose(inertia.inertia, np.diag(np.diag(inertia.inertia)), atol=TOL)


def _planar_tip(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Forward kinematics of a planar 3R arm with Table 1's lengths, written by hand."""
    lengths = [TABLE_1[link][0] for link in ("link1", "link2", "link3")]
    angles = np.cumsum(q)
    tip = np.array(
        [
            sum(L * np.cos(a) for L, a in zip(lengths, angles, strict=True)),
            sum(L * np.sin(a) for L, a in zip(lengths, angles, strict=True)),
            0.0,
        ]
    )
    return tip, float(angles[-1])


@pytest.mark.parametrize("seed", range(5))
def test_planar_arm_tool_frame_is_at_the_tip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, 3)
    model, data = _planar_model()
    pin.framesForwardKinematics(model, data, q)
    tool = data.oMf[model.getFrameId("tool")]
    tip, heading = _planar_tip(q)
    np.testing.assert_allclose(tool.translation, tip, atol=TOL)
    # The tool's x axis points along link 3.
    np.testing.assert_allclose(tool.rotation, pin.rpy.rpyToMatrix(0.0, 0.0, heading), atol=TOL)


def test_planar_arm_centres_of_mass_are_mid_link_in_xml() -> None:
    root = ET.parse(PLANAR).getroot()
    for link in root.iter("link"):
        name = link.get("name")
        if name not in TABLE_1:
            continue
        length, mass, izz = TABLE_1[name]
        inertial = link.find("inertial")
        assert inertial is not None, name
        xyz = [float(x) for x in inertial.find("origin").get("xyz").split()]
        np.testing.assert_allclose(xyz, [length / 2, 0.0, 0.0], atol=TOL)
        assert float(inertial.find("mass").get("value")) == pytest.approx(mass, abs=TOL)
        assert float(inertial.find("inertia").get("izz")) == pytest.approx(izz, abs=TOL)


def test_every_arm_link_has_visual_geometry() -> None:
    model, _ = _planar_model()
    geometry = pin.buildGeomFromUrdf(
        model, str(PLANAR), pin.GeometryType.VISUAL, package_dirs=[str(URDF_DIR)]
    )
    with_visual = {model.frames[obj.parentFrame].name for obj in geometry.geometryObjects}
    # Every link that carries mass, and the base; the massless tool link is just a frame.
    assert with_visual >= {"base_link", *TABLE_1}
    root = ET.parse(PLANAR).getroot()
    massive = {link.get("name") for link in root.iter("link") if link.find("inertial") is not None}
    assert massive == set(TABLE_1)


def test_object_is_table_1() -> None:
    model = pin.buildModelFromUrdf(str(OBJECT))
    assert model.nq == 0
    body = model.frames[model.getFrameId("object")]
    assert body.inertia.mass == pytest.approx(OBJECT_MASS, abs=TOL)
    assert body.inertia.inertia[2, 2] == pytest.approx(OBJECT_IZZ, abs=TOL)
    # The object's body frame is its centre of mass.
    np.testing.assert_allclose(body.inertia.lever, np.zeros(3), atol=TOL)


def test_object_grasp_and_contact_are_its_two_ends() -> None:
    model = pin.buildModelFromUrdf(str(OBJECT))
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(0))
    for name in ("grasp", "contact", "object"):
        assert model.existFrame(name), name
    grasp = data.oMf[model.getFrameId("grasp")]
    contact = data.oMf[model.getFrameId("contact")]
    centre = data.oMf[model.getFrameId("object")]
    gap = contact.translation - grasp.translation
    assert np.linalg.norm(gap) == pytest.approx(OBJECT_LENGTH, abs=TOL)
    np.testing.assert_allclose(gap, [OBJECT_LENGTH, 0.0, 0.0], atol=TOL)
    np.testing.assert_allclose(
        (grasp.translation + contact.translation) / 2, centre.translation, atol=TOL
    )
    # The contact frame's x axis points back into the object, the direction of the push.
    np.testing.assert_allclose(contact.rotation[:, 0], [-1.0, 0.0, 0.0], atol=ANGLE_TOL)
    np.testing.assert_allclose(grasp.rotation, np.eye(3), atol=TOL)


def test_object_inertia_in_xml() -> None:
    root = ET.parse(OBJECT).getroot()
    inertial = root.find("link[@name='object']/inertial")
    assert inertial is not None
    assert float(inertial.find("mass").get("value")) == pytest.approx(OBJECT_MASS, abs=TOL)
    assert float(inertial.find("inertia").get("izz")) == pytest.approx(OBJECT_IZZ, abs=TOL)
