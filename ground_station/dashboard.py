"""The live web page: a stdlib HTTP server on 127.0.0.1 in a thread.

Routes: ``/`` the page (``static/dashboard.html``, vanilla JS + canvas, nothing fetched from the
internet), ``/state.json`` the current ``LiveState.snapshot()`` as strict JSON (``state_json``:
the page's ``JSON.parse`` refuses NaN and Infinity, so non-finite numbers are null; the page polls
it every 100 ms, 10 Hz), ``/healthz``.  Binding anything but loopback is refused, and so is a
request whose Host header is not this server's loopback address (a page elsewhere that rebinds
its own name to 127.0.0.1 cannot read the state): 403.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

from archytas.bus.zenoh_bus import is_loopback_host
from archytas.runio import dumps_strict


def state_json(snapshot: dict) -> bytes:
    """The body of ``/state.json``: RFC 8259 JSON, non-finite numbers as null."""
    return dumps_strict(snapshot).encode()


def page_html() -> bytes:
    return resources.files("ground_station").joinpath("static/dashboard.html").read_bytes()


class DashboardServer:
    def __init__(self, snapshot: Callable[[], dict], port: int, host: str = "127.0.0.1"):
        if not is_loopback_host(host) or host == "localhost":
            raise ValueError(f"dashboard host {host!r}: the bench serves on a loopback address "
                             "only (127.0.0.0/8, ::1)")
        page = page_html()

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # quiet: the node log is for events
                pass

            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def _host_ok(self) -> bool:
                port = self.server.server_address[1]
                host = self.headers.get("Host", "")
                return host in (f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}",
                                f"{self.server.server_address[0]}:{port}")

            def do_GET(self) -> None:
                if not self._host_ok():
                    self._send(403, b"forbidden: Host is not this loopback server", "text/plain")
                    return
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(200, page, "text/html; charset=utf-8")
                elif path == "/state.json":
                    body = state_json(snapshot())
                    self._send(200, body, "application/json")
                elif path == "/healthz":
                    self._send(200, b"ok", "text/plain")
                else:
                    self._send(404, b"not found", "text/plain")

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="dashboard",
                                        daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def start(self) -> DashboardServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
