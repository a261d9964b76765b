"""The meshcat playback in a real browser: headless Chromium draws the arms and they move.

Chromium is driven through its DevTools protocol (over tornado's websocket client, which
meshcat already needs), so the test installs nothing; ``.ci/install-browser`` installs
Chromium and the test skips, saying so, when it is missing. Screenshots are kept in
``tests/artifacts/`` for a human to look at. The planar paper case is played offline and
live (both show the same legend); the spatial Panda case offline, with every mesh of its
COLLADA files; and every named arm alone (``viz_arm_NAME.png``, marked ``slow``).
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import os
import shutil
import signal
import subprocess
import time
import urllib.request
import xml.etree.ElementTree as ElementTree
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path

import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest
import tornado.websocket

from coopctrl import viz
from coopctrl.arms import ARMS
from coopctrl.experiment import execute
from coopctrl.robots import RobotDescription, load_model, resolve
from coopctrl.runio import load_run
from coopctrl.scenario import load_scenario

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--window-size=1024,768",
    "--remote-debugging-port=0",
)
TIMEOUT = 20.0  # [s] for Chromium to start and for a page to load its animation
MIN_ARM_PIXELS = 0.005  # fraction of the picture
MIN_MOTION_PIXELS = 0.003  # fraction of the picture that must change between two times
MIN_MARKER_PIXELS = 0.001  # fraction of the picture
DISTURBANCE = (0.05, 0.1)  # [s] window of the leader disturbance in the test run
MIN_NODE_PIXELS = 0.005  # fraction of the picture that each spatial arm and the box cover
CHANGED = 0.1  # summed RGB change of a pixel that counts as drawn by a hidden node
COLLADA = "{http://www.collada.org/2005/11/COLLADASchema}"
ROLES = ("leader", "follower", "object")  # the URDFs of a run, by node


def visual_meshes(roles: tuple[str, ...] = ROLES) -> str:
    """JS: the three.js meshes under each URDF's visual nodes, and how many have a material
    list holding something else than materials (three.js draws none of their triangles)."""
    return f"""(() => {{
  const counts = {{}}, root = viewer.scene.getObjectByName('coopctrl');
  for (const role of {json.dumps(list(roles))}) {{
    const visuals = root && root.getObjectByName(role)?.getObjectByName('visuals');
    for (const link of visuals ? visuals.children : []) {{
      let meshes = 0, broken = 0;
      link.traverse(o => {{ if (!o.isMesh) return; meshes += 1;
        const list = Array.isArray(o.material) ? o.material : [o.material];
        broken += list.every(m => m && m.isMaterial) ? 0 : 1; }});
      counts[`${{role}}/${{link.name}}`] = [meshes, broken];
    }} }}
  return counts; }})()"""


LEGEND = "document.getElementById('coopctrl-legend').innerText"

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (CI installs it with .ci/install-browser)"
)


class DevTools:
    """A minimal Chrome DevTools protocol client for one page."""

    def __init__(self, socket: tornado.websocket.WebSocketClientConnection) -> None:
        self._socket = socket
        self._last_id = 0

    async def call(self, method: str, **params) -> dict:
        self._last_id += 1
        await self._socket.write_message(
            json.dumps({"id": self._last_id, "method": method, "params": params})
        )
        while True:
            text = await self._socket.read_message()
            if text is None:
                raise RuntimeError(f"Chromium closed the connection during {method}")
            message = json.loads(text)
            if message.get("id") == self._last_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]

    async def evaluate(self, expression: str):
        result = await self.call(
            "Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression!r} raised {result['exceptionDetails']}")
        return result["result"].get("value")

    async def wait_for(self, expression: str) -> None:
        deadline = time.monotonic() + TIMEOUT
        while not await self.evaluate(expression):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{expression!r} still false after {TIMEOUT} s")
            await asyncio.sleep(0.1)

    async def screenshot(self) -> bytes:
        # Two animation frames, so that meshcat has rendered what was just set.
        await self.evaluate(
            "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"
        )
        return base64.b64decode((await self.call("Page.captureScreenshot", format="png"))["data"])


@pytest.fixture(scope="module")
def chromium(tmp_path_factory) -> Iterator[str]:
    """A headless Chromium with a fresh profile; yields its page's DevTools websocket URL."""
    profile = tmp_path_factory.mktemp("chromium-profile")
    process = subprocess.Popen(
        [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + TIMEOUT
        while not (port_file.is_file() and port_file.read_text().strip()):
            if process.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"Chromium did not start (exit code {process.poll()})")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=TIMEOUT) as reply:
            pages = [target for target in json.load(reply) if target["type"] == "page"]
        yield pages[0]["webSocketDebuggerUrl"]
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """A short fig2 run with a leader disturbance in it."""
    pulse = {"arm": "leader", "start": DISTURBANCE[0], "end": DISTURBANCE[1]}
    config = load_scenario(
        "fig2", {"duration": 0.2, "disturbance": [{**pulse, "torque": [5.0, 2.0, 0.5]}]}
    )
    folder = tmp_path_factory.mktemp("run")
    execute(config, "inverse-dynamics", folder, figures=False)
    return folder


def urdf_meshes(run_folder: Path) -> dict[str, int]:
    """Three.js meshes each visual geometry of a run's URDFs makes, by ``role/node``.

    One per mesh a COLLADA file places (they are sent one per document), else one.
    """
    system = viz.run_system(load_run(run_folder))
    counts = {}
    for role, description in system.descriptions.items():
        counts.update(description_meshes(description, role))
    return counts


def description_meshes(description: RobotDescription, role: str) -> dict[str, int]:
    """Three.js meshes each visual geometry of one URDF makes, by ``role/node``.

    One per mesh a COLLADA file places (they are sent one per document), else one.
    """
    geometry = pin.buildGeomFromUrdf(
        load_model(description),
        str(description.urdf_path),
        pin.GeometryType.VISUAL,
        package_dirs=[str(folder) for folder in description.package_dirs],
    )
    counts = {}
    for item in geometry.geometryObjects:
        placed = 1
        if item.meshPath.endswith(".dae"):
            file = ElementTree.parse(item.meshPath).getroot()
            placed = max(1, sum(1 for _ in file.iter(f"{COLLADA}instance_geometry")))
        counts[f"{role}/{item.name}"] = placed
    return counts


def on_loaded_page(
    websocket_url: str,
    page_url: str,
    meshes: int,
    work: Callable[[DevTools], Awaitable],
    roles: tuple[str, ...] = ROLES,
):
    """Load ``page_url``, wait until it is drawn, and return what ``work`` does with it.

    The page is ready when its legend and at least ``meshes`` three.js meshes of the URDFs'
    visuals have arrived, and its animation if it shows a run.
    """

    async def session():
        socket = await tornado.websocket.websocket_connect(
            websocket_url, max_message_size=64 * 2**20
        )
        try:
            page = DevTools(socket)
            await page.call("Page.enable")
            await page.call("Page.navigate", url=page_url)
            animated = "viewer.animator.actions.length > 0" if roles == ROLES else "true"
            await page.wait_for(
                "typeof viewer !== 'undefined' && document.getElementById('coopctrl-legend')"
                f" && {animated} && Object.values({visual_meshes(roles)})"
                f".reduce((n, [m]) => n + m, 0) >= {meshes}"
            )
            return await work(page)
        finally:
            socket.close()

    return asyncio.run(session())


def shots_at_times(websocket_url: str, page_url: str, meshes: int, times: dict[str, float]):
    """Load ``page_url``, then for each named time scrub the animation there and screenshot.

    Returns the animation's duration as the page sees it, its legend's text and the PNGs
    by name.
    """

    async def work(page: DevTools) -> tuple[float, str, dict[str, bytes]]:
        duration = await page.evaluate("viewer.animator.duration")
        legend = await page.evaluate(LEGEND)
        shots = {}
        for name, t in times.items():
            # What a user does: pause, then drag the Animations panel's time slider.
            await page.evaluate(
                f"viewer.animator.pause(); viewer.animator.time_scrubber.setValue({t}); true"
            )
            shots[name] = await page.screenshot()
        return duration, legend, shots

    return on_loaded_page(websocket_url, page_url, meshes, work)


def keep(name: str, png: bytes) -> np.ndarray:
    """Save a screenshot under tests/artifacts and return its RGB pixels in [0, 1]."""
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / name).write_bytes(png)
    return matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3]


def arm_pixels(image: np.ndarray) -> np.ndarray:
    """The links' URDF colour, rgba(0.93, 0.55, 0.14): red above green above blue."""
    red, green, blue = image[..., 0], image[..., 1], image[..., 2]
    return (red > 0.45) & (red > green + 0.15) & (green > blue + 0.15)


def marker_pixels(image: np.ndarray) -> np.ndarray:
    """The disturbance marker's red: green and blue alike, both well below red."""
    red, green, blue = image[..., 0], image[..., 1], image[..., 2]
    return (red > green + 0.3) & (np.abs(green - blue) < 0.1)


def check_drawn_and_moving(first: np.ndarray, last: np.ndarray) -> None:
    for image in (first, last):
        assert image.std() > 0.05, "the picture is uniform: nothing is drawn"
        assert arm_pixels(image).mean() > MIN_ARM_PIXELS, "no arm is drawn"
    moved = arm_pixels(first) ^ arm_pixels(last)
    assert moved.mean() > MIN_MOTION_PIXELS, "the arms do not move between the two times"


@pytest.fixture(scope="module")
def offline_legend() -> dict[str, str]:
    """The offline page's legend text, as the offline test saw it (for the live test)."""
    return {}


def test_offline_html_draws_moving_arms(chromium, run_folder, tmp_path, offline_legend):
    page = viz.play(run_folder, html=tmp_path / "run.html")
    end = float(load_run(run_folder).signals["t"][-1])  # [s]
    duration, offline_legend["text"], shots = shots_at_times(
        chromium,
        page.as_uri(),
        sum(urdf_meshes(run_folder).values()),
        {"start": 0.0, "disturbed": sum(DISTURBANCE) / 2, "end": end},
    )
    assert duration == pytest.approx(end)  # the page's clock is the run's
    images = {name: keep(f"viz_offline_{name}.png", png) for name, png in shots.items()}
    check_drawn_and_moving(images["start"], images["end"])
    assert marker_pixels(images["disturbed"]).mean() > MIN_MARKER_PIXELS
    assert not marker_pixels(images["start"]).any()
    assert not marker_pixels(images["end"]).any()


def test_live_viewer_draws_moving_arms(chromium, run_folder, offline_legend):
    url = viz.play(run_folder, open_server=False)
    try:
        assert url.startswith("http://127.0.0.1:")
        end = float(load_run(run_folder).signals["t"][-1])  # [s]
        duration, legend, shots = shots_at_times(
            chromium, url, sum(urdf_meshes(run_folder).values()), {"start": 0.0, "end": end}
        )
    finally:
        viz.close()
    assert duration == pytest.approx(end)
    assert "N per m" in legend and "fig2 / inverse-dynamics" in legend
    if "text" in offline_legend:  # the offline test ran first, as in the file's order
        assert legend == offline_legend["text"]
    images = {name: keep(f"viz_live_{name}.png", png) for name, png in shots.items()}
    check_drawn_and_moving(images["start"], images["end"])


@pytest.fixture(scope="module")
def panda_folder(tmp_path_factory) -> Path:
    """A short run of the two Pandas (fingers locked) carrying the box."""
    config = load_scenario("panda_box").override(["duration=0.2"])
    folder = tmp_path_factory.mktemp("panda")
    execute(config, "adaptive-robust", folder, figures=False)
    return folder


def drawn_by(shown: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Pixels that change when a node is hidden: the ones it draws."""
    return np.abs(shown - hidden).sum(axis=-1) > CHANGED


@pytest.mark.slow
def test_offline_html_draws_both_pandas_and_the_box(chromium, panda_folder, tmp_path):
    """Every mesh of every link arrives with real materials; the arms flank the box."""
    page_path = viz.play(panda_folder, html=tmp_path / "panda.html")
    expected = urdf_meshes(panda_folder)

    async def work(page: DevTools) -> tuple[dict, dict[str, bytes]]:
        counts = await page.evaluate(visual_meshes())
        await page.evaluate(
            "viewer.animator.pause(); viewer.animator.time_scrubber.setValue(0); true"
        )
        shots = {"all": await page.screenshot()}
        for node in ("leader", "follower", "object"):
            path = f"['meshcat', '{viz.ROOT}', '{node}']"
            show = "viewer.set_property({path}, 'visible', {}); viewer.set_dirty(); true"
            await page.evaluate(show.format("false", path=path))
            shots[node] = await page.screenshot()
            await page.evaluate(show.format("true", path=path))
        return counts, shots

    counts, shots = on_loaded_page(chromium, page_path.as_uri(), sum(expected.values()), work)
    assert {node: meshes for node, (meshes, _) in counts.items()} == expected
    assert not [node for node, (_, broken) in counts.items() if broken]
    image = keep("viz_panda_offline.png", shots["all"])
    assert image.std() > 0.05, "the picture is uniform: nothing is drawn"
    columns = {}
    for node in ("leader", "follower", "object"):
        mask = drawn_by(
            image, matplotlib.image.imread(io.BytesIO(shots[node]), format="png")[..., :3]
        )
        assert mask.mean() > MIN_NODE_PIXELS, f"the {node} is not drawn"
        columns[node] = np.nonzero(mask)[1].mean()
    # The camera looks along +y: the leader (x = 0) is left of the box, the follower right.
    assert columns["leader"] < columns["object"] < columns["follower"]


@pytest.mark.slow  # 5-30 s an arm in software rendering
@pytest.mark.parametrize("name", sorted(ARMS))
def test_every_named_arm_is_drawn_with_every_mesh(chromium, name, tmp_path):
    """Each arm alone at its seed posture: every mesh arrives whole and the arm is drawn."""
    page_path = viz.arm_page(name, tmp_path / f"{name}.html")
    expected = description_meshes(resolve(name), "arm")

    async def work(page: DevTools) -> tuple[dict, dict[str, bytes]]:
        counts = await page.evaluate(visual_meshes(("arm",)))
        shots = {"all": await page.screenshot()}
        path = f"['meshcat', '{viz.ROOT}', 'arm']"
        await page.evaluate(f"viewer.set_property({path}, 'visible', false); viewer.set_dirty()")
        shots["hidden"] = await page.screenshot()
        return counts, shots

    counts, shots = on_loaded_page(
        chromium, page_path.as_uri(), sum(expected.values()), work, roles=("arm",)
    )
    assert {node: meshes for node, (meshes, _) in counts.items()} == expected
    assert not [node for node, (_, broken) in counts.items() if broken]
    image = keep(f"viz_arm_{name}.png", shots["all"])
    hidden = matplotlib.image.imread(io.BytesIO(shots["hidden"]), format="png")[..., :3]
    assert drawn_by(image, hidden).mean() > MIN_NODE_PIXELS, f"{name} is not drawn"
