"""Where a scene's meshcat commands go: a meshcat server, or one offline page, each mesh once.

:class:`SharedMeshes` stands where meshcat's window stands (``meshcat.Visualizer(window=...)``):
a mesh already sent to another node is sent as a copy of that node, which the page script
clones in the browser (two identical arms send their meshes once). :class:`RecordedScene`
keeps the commands as meshcat's server keeps them and writes them as one HTML file that
opens offline, with no server started. The page script also draws coopctrl's legend; it
reaches the browser as a meshcat ``set_control`` command, whose callback meshcat's viewer
evaluates, so the live page (meshcat's own) and the offline one run the same script.
"""

from __future__ import annotations

import base64
import gzip
import hashlib
import html
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import umsgpack
from meshcat.servers.tree import SceneTree, find_node, walk
from meshcat.servers.zmqserver import MESHCAT_COMMANDS, VIEWER_ROOT

Command = dict[str, Any]

#: Installs coopctrl's command types in meshcat's viewer (``viewer`` is the page's global):
#: ``coopctrl_copy`` clones the object of node ``source`` into node ``path`` (Three.js'
#: clone shares geometry and materials), ``coopctrl_legend`` shows the legend and titles
#: the page. Evaluated by meshcat's ``set_control``; the button it returns toggles the legend.
PAGE_SCRIPT = """(() => {
  const split = path => path.split("/").filter(part => part.length > 0);
  const handle = viewer.handle_command.bind(viewer);
  viewer.handle_command = command => {
    if (command.type === "coopctrl_copy") {
      const source = viewer.scene_tree.find(split(command.source).concat(["<object>"]));
      viewer.set_object(split(command.path), source.object.clone());
      viewer.set_dirty();
    } else if (command.type === "coopctrl_legend") {
      let legend = document.getElementById("coopctrl-legend");
      if (legend === null) {
        legend = document.createElement("div");
        legend.id = "coopctrl-legend";
        document.body.appendChild(legend);
      }
      legend.setAttribute("style", command.style);
      legend.innerHTML = command.html;
      document.title = command.title;
    } else {
      handle(command);
    }
  };
  return () => {
    const legend = document.getElementById("coopctrl-legend");
    if (legend !== null) legend.hidden = !legend.hidden;
  };
})()"""

LEGEND_STYLE = (
    "position:absolute;left:8px;bottom:8px;font:12px sans-serif;"
    "background:rgba(255,255,255,0.8);padding:4px 8px;border-radius:4px"
)


class ViewerCommand:
    """A command of meshcat's viewer that meshcat's Python side has no class for."""

    def __init__(self, data: Command) -> None:
        self.data = data

    def lower(self) -> Command:
        return self.data


def page_script_command(path: str) -> ViewerCommand:
    """The ``set_control`` command that installs :data:`PAGE_SCRIPT` (send it first)."""
    return ViewerCommand(
        {"type": "set_control", "name": "coopctrl legend", "callback": PAGE_SCRIPT, "path": path}
    )


def legend_command(path: str, title: str, lines: list[str]) -> ViewerCommand:
    """The legend: ``title`` in bold above ``lines`` (plain text, escaped here)."""
    body = "<br>".join(html.escape(line) for line in lines)
    return ViewerCommand(
        {
            "type": "coopctrl_legend",
            "path": path,
            "title": f"coopctrl: {title}",
            "style": LEGEND_STYLE,
            "html": f"<b>{html.escape(title)}</b><br>{body}",
        }
    )


def server_delivery(window: Any) -> Callable[[str, bytes, bytes], None]:
    """Deliver commands to the meshcat server of ``window`` (a meshcat ``ViewerWindow``)."""

    def deliver(kind: str, path: bytes, packed: bytes) -> None:
        window.zmq_socket.send_multipart([kind.encode(), path, packed])
        window.zmq_socket.recv()

    return deliver


class SharedMeshes:
    """meshcat's window interface (``send``): each distinct object is sent once.

    A ``set_object`` whose object, its uuids aside, was sent before to another node goes as
    ``coopctrl_copy`` of that node. meshcat's server keeps and forwards only its own command
    types, so the types it does not know travel as properties of their node (the server
    keeps a node's properties and replays them, in order, after the node's object).
    """

    def __init__(self, deliver: Callable[[str, bytes, bytes], None]) -> None:
        self._deliver = deliver
        self._sources: dict[bytes, str] = {}
        self.copies = 0  # objects sent as copies

    def send(self, command: Any) -> None:
        data = command.lower()
        if data["type"] == "set_object":
            key = _content_key(data["object"])
            source = self._sources.setdefault(key, data["path"])
            if source != data["path"]:
                data = {"type": "coopctrl_copy", "path": data["path"], "source": source}
                self.copies += 1
        kind = data["type"] if data["type"] in MESHCAT_COMMANDS else "set_property"
        self._deliver(kind, data["path"].encode(), umsgpack.packb(data))


def _content_key(value: Any) -> bytes:
    """A digest of an object's lowered form that two copies share: uuids numbered in order."""
    uuids: dict[str, int] = {}

    def gather(item: Any) -> None:
        if isinstance(item, dict):
            if isinstance(item.get("uuid"), str):
                uuids.setdefault(item["uuid"], len(uuids))
            for child in item.values():
                gather(child)
        elif isinstance(item, list):
            for child in item:
                gather(child)

    gather(value)
    packed = umsgpack.packb(value)
    for uuid, index in uuids.items():
        packed = packed.replace(uuid.encode(), f"#{index}".encode())
    return hashlib.sha256(packed).digest()


class RecordedScene:
    """A stand-in for meshcat's server: the scene tree it would keep, written as one page.

    :meth:`store` follows meshcat's ``ZMQWebSocketBridge.handle_zmq`` (a new object clears
    the node's properties; a delete drops the subtree) and :meth:`commands` replays the
    tree in the order the server sends it to a browser.
    """

    def __init__(self) -> None:
        self.tree = SceneTree()

    def store(self, kind: str, path: bytes, packed: bytes) -> None:
        names = [name for name in path.decode().split("/") if name]
        if kind == "delete":
            if not names:
                self.tree = SceneTree()
            else:
                find_node(self.tree, names[:-1]).pop(names[-1], None)
            return
        node = find_node(self.tree, names)
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed

    def commands(self) -> list[bytes]:
        """The packed commands, node by node: object, properties, transform, animation."""
        ordered = []
        for node in walk(self.tree):
            if node.object is not None:
                ordered.append(node.object)
            ordered.extend(node.properties)
            for last in (node.transform, node.animation):
                if last is not None:
                    ordered.append(last)
        return ordered

    def html(self, title: str) -> str:
        """One self-contained page: meshcat's viewer and the scene, gzipped, in order.

        gzip's fastest level: 13 % larger than its default, 6 times faster here.
        """
        commands = self.commands()
        packed = gzip.compress(b"".join(commands), compresslevel=1, mtime=0)
        scene = base64.b64encode(packed).decode()
        viewer = (Path(VIEWER_ROOT) / "main.min.js").read_text()
        return _PAGE.format(
            title=html.escape(f"coopctrl: {title}"),
            viewer=viewer,
            lengths=json.dumps([len(command) for command in commands]),
            scene=scene,
        )


#: The offline page: meshcat's viewer, then the scene's commands applied one after another
#: (the copies need their source first), decompressed by the browser (DecompressionStream).
_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
</script>
<script id="coopctrl-scene" type="application/gzip;base64" data-lengths="{lengths}">
{scene}
</script>
<script>
(async () => {{
  const element = document.getElementById("coopctrl-scene");
  const text = atob(element.textContent.trim());
  const packed = new Uint8Array(text.length);
  for (let i = 0; i < text.length; i++) packed[i] = text.charCodeAt(i);
  const stream = new Blob([packed]).stream().pipeThrough(new DecompressionStream("gzip"));
  const bytes = new Uint8Array(await new Response(stream).arrayBuffer());
  let start = 0;
  for (const length of JSON.parse(element.dataset.lengths)) {{
    viewer.handle_command_bytearray(bytes.slice(start, start + length));
    start += length;
  }}
}})();
</script>
</body>
</html>
"""
