"""Box objects and example-robot-data arms with locked gripper joints."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coopctrl.errors import GainError
from coopctrl.objects import box_inertia, box_urdf
from coopctrl.robots import load_model, resolve


def test_box_urdf_has_the_inertia_and_frames_asked_for(tmp_path):
    path = box_urdf([0.4, 0.2, 0.1], 8.0, folder=tmp_path)
    model = pin.buildModelFromUrdf(str(path))
    body = model.frames[model.getFrameId("object")]
    np.testing.assert_allclose(body.inertia.mass, 8.0)
    np.testing.assert_allclose(np.diag(body.inertia.inertia), box_inertia([0.4, 0.2, 0.1], 8.0))
    grasp = model.frames[model.getFrameId("grasp")].placement
    contact = model.frames[model.getFrameId("contact")].placement
    np.testing.assert_allclose(contact.translation - grasp.translation, [0.4, 0, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("size", "mass", "inertia"),
    [([0.1, 0.0, 0.1], 1.0, None), ([0.1, 0.1, 0.1], -1.0, None), ([0.1] * 3, 1.0, [1, 1, 5])],
)
def test_box_rejects_unphysical_input(size, mass, inertia):
    with pytest.raises(GainError):
        box_urdf(size, mass, inertia)


def test_panda_fingers_are_locked():
    model = load_model(resolve("panda"))
    assert model.nq == model.nv == 7
    assert model.existFrame("panda_hand_tcp")
