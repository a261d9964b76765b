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


def _make_and_read(folder: str) -> int:
    """Make the same box 200 times and read it back each time; the reads that were whole."""
    from coopctrl.objects import box_urdf

    whole = 0
    for _ in range(200):
        path = box_urdf([0.3, 0.2, 0.2], 4.0, folder=folder)
        whole += path.read_text().rstrip().endswith("</robot>")
    return whole


def test_processes_making_the_same_box_never_read_half_a_file(tmp_path):
    """Box URDFs are named by their content and written whole (renamed into place), so
    two processes that make one box at once (pytest-xdist workers, sweep workers) each
    read the whole file."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(2) as pool:
        counts = pool.map(_make_and_read, [str(tmp_path)] * 4)
    assert counts == [200] * 4
    assert [p.name for p in tmp_path.iterdir()] == [
        next(tmp_path.glob("box-*.urdf")).name
    ]  # one file, no temporary left
