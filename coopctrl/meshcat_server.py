"""coopctrl's meshcat server: meshcat's ZeroMQ-to-websocket bridge, on loopback only.

meshcat 0.3.2's own server (``meshcat.servers.zmqserver``) starts its web server with
tornado's ``listen(port)`` and no address, which binds every interface (0.0.0.0 and [::]),
so anyone who can reach the machine could load the scene. This is the same bridge with
the web server bound to :data:`LOOPBACK` only; its ZeroMQ socket is on 127.0.0.1, as in
meshcat. Run as ``python -m coopctrl.meshcat_server`` (:func:`coopctrl.viz.start_viewer`
does): it prints ``zmq_url=...`` and ``web_url=...`` as meshcat's does, and stops when the
process that started it ends.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket

import tornado.httpserver
import tornado.ioloop
import tornado.netutil
import tornado.web
from meshcat.servers.zmqserver import (
    VIEWER_HTML,
    VIEWER_ROOT,
    StaticFileHandlerNoCache,
    WebSocketHandler,
    ZMQWebSocketBridge,
)

#: The addresses the web server listens on; ::1 is skipped where IPv6 is unavailable.
LOOPBACK = ("127.0.0.1", "::1")
_NO_IPV6 = (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT)
PARENT_POLL = 1.0  # [s] how often the server checks that its parent still runs


class LoopbackApplication(tornado.web.Application):
    """A tornado application whose :meth:`listen` binds the loopback addresses only."""

    def listen(
        self, port: int, address: str | None = None, **kwargs
    ) -> tornado.httpserver.HTTPServer:
        """Listen on ``port`` of 127.0.0.1 (and ::1); ``address`` is ignored.

        An ``OSError`` (the port is taken) lets meshcat's port search try the next one.
        """
        sockets: list[socket.socket] = []
        try:
            for host in LOOPBACK:
                try:
                    sockets += tornado.netutil.bind_sockets(port, host)
                except OSError as error:
                    if host == "::1" and (error.errno in _NO_IPV6 or not socket.has_ipv6):
                        continue
                    raise
        except OSError:
            for bound in sockets:
                bound.close()
            raise
        server = tornado.httpserver.HTTPServer(self, **kwargs)
        server.add_sockets(sockets)
        return server


class LoopbackBridge(ZMQWebSocketBridge):
    """meshcat's bridge with its web server on :class:`LoopbackApplication`."""

    def make_app(self) -> LoopbackApplication:
        return LoopbackApplication(
            [
                (
                    r"/static/(.*)",
                    StaticFileHandlerNoCache,
                    {"path": VIEWER_ROOT, "default_filename": VIEWER_HTML},
                ),
                (r"/", WebSocketHandler, {"bridge": self}),
            ]
        )


def main() -> None:
    """Start the bridge, print its URLs, serve until the parent process ends."""
    parent = os.getppid()
    bridge = LoopbackBridge()
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def check_parent() -> None:
        if os.getppid() != parent:
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(check_parent, PARENT_POLL * 1000).start()
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


if __name__ == "__main__":
    main()
