"""The monitor's web server: the standard library's ``ThreadingHTTPServer`` in a daemon thread.

- ``GET /`` and ``/static/...``: the page (package data; nothing from the internet).
- ``GET /api/state``: the newest snapshot (SPEC.md §8). ``GET /events``: Server-Sent Events, one
  ``data:`` line per new snapshot; a slow reader skips snapshots instead of queueing them.
- ``POST /api/calibrate {"seconds": N}``, ``POST /api/calibration/save``,
  ``POST /api/calibration/discard``, ``POST /api/recalibration {"enabled": BOOL}``,
  ``POST /api/recalibration/accept {"sensor": ID}`` (a proposed re-calibration): requests for
  the loop (the fusion core is not thread-safe), answered when the loop has done them.

Every request is checked (size, JSON types, ranges) and bad ones get a 4xx JSON error; with a
key, every request must carry it (``X-Kuatro-Key`` header, ``Authorization: Bearer KEY``, or
``?key=`` for the page and the event stream, which a browser cannot give headers).
"""

from __future__ import annotations

import hmac
import html
import json
import logging
import math
import queue
import socket
import threading
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, quote, urlsplit

from kuatro.errors import ConfigError

log = logging.getLogger("kuatro.plugins.views.monitor")

MAX_BODY = 4096  # bytes: the largest control request is a few dozen
MAX_STREAMS = 16  # open event streams (each holds a thread)
LOOP_WAIT_S = 10.0  # how long a control request waits for the loop to take it
CALIBRATE_WAIT_S = 300.0  # how long POST /api/calibrate waits for the calibration itself
KEEPALIVE_S = 15.0
STATIC = {
    "index.html": "text/html; charset=utf-8",
    "monitor.js": "text/javascript; charset=utf-8",
    "monitor.css": "text/css; charset=utf-8",
}


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        import ipaddress

        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class HttpError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass
class Request:
    """A control request for the loop: ``kind`` and its checked ``payload``; the loop sets the
    future's result to ``(status, body)``."""

    kind: str
    payload: dict[str, Any]
    future: Future[tuple[int, dict[str, Any]]]


class Hub:
    """What the HTTP threads and the loop share: the newest snapshot and the request queue.

    The loop calls ``publish`` (never blocks on a reader) and ``take_requests``; the HTTP
    threads call ``latest``, ``wait_newer`` and ``ask``.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._state: dict[str, Any] = {}
        self._encoded: bytes | None = b"{}"
        self._seq = 0
        self._closed = False
        self.requests: queue.Queue[Request] = queue.Queue(maxsize=64)

    def publish(self, state: dict[str, Any]) -> None:
        with self._cond:
            self._state, self._encoded = state, None  # encoded lazily, by the first reader
            self._seq += 1
            self._cond.notify_all()

    def latest(self) -> tuple[int, bytes]:
        """The newest snapshot, encoded once by whichever reader asks first. The encoding runs
        outside the lock, so the loop's ``publish`` never waits for it."""
        with self._cond:
            seq, state, encoded = self._seq, self._state, self._encoded
        if encoded is None:
            encoded = encode_state(state)
            with self._cond:
                if self._seq == seq:
                    self._encoded = encoded
        return seq, encoded

    def wait_newer(self, seq: int, timeout: float) -> tuple[int, bytes] | None:
        """The newest snapshot once it is newer than ``seq``; None on timeout or close."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > seq or self._closed, timeout):
                return None
            if self._closed:
                return None
        return self.latest()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def ask(self, kind: str, payload: dict[str, Any]) -> Future[tuple[int, dict[str, Any]]]:
        future: Future[tuple[int, dict[str, Any]]] = Future()
        try:
            self.requests.put_nowait(Request(kind, payload, future))
        except queue.Full:
            raise HttpError(503, "too many control requests waiting; try again") from None
        return future

    def take_requests(self) -> list[Request]:
        out = []
        while True:
            try:
                out.append(self.requests.get_nowait())
            except queue.Empty:
                return out


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def encode_state(state: dict[str, Any]) -> bytes:
    """Strict JSON (a browser's ``JSON.parse`` rejects NaN): a number that is not finite, which
    the snapshot should never hold, becomes null rather than breaking every reader."""
    try:
        return json.dumps(state, separators=(",", ":"), allow_nan=False).encode()
    except ValueError:
        log.debug("monitor: a snapshot held a number that is not finite; sent as null")
        return json.dumps(_finite(state), separators=(",", ":"), allow_nan=False).encode()


def check_calibrate(body: Any, max_seconds: float) -> dict[str, Any]:
    if not isinstance(body, dict):
        raise HttpError(400, 'expected a JSON object like {"seconds": 20}')
    unknown = sorted(set(body) - {"seconds"})
    if unknown:
        raise HttpError(400, f"unknown field {unknown[0]!r}")
    seconds = body.get("seconds")
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
        raise HttpError(400, f'"seconds" must be a number of seconds, got {seconds!r}'[:200])
    if not 1 <= seconds <= max_seconds:
        raise HttpError(422, f'"seconds" must be between 1 and {max_seconds:g} (the monitor keeps {max_seconds:g} s)')
    return {"seconds": float(seconds)}


def check_empty(body: Any) -> dict[str, Any]:
    if body is not None and body != {}:
        raise HttpError(400, "expected no body or {}")
    return {}


def check_recalibration(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) != {"enabled"} or not isinstance(body["enabled"], bool):
        raise HttpError(400, 'expected {"enabled": true} or {"enabled": false}')
    return {"enabled": body["enabled"]}


def check_accept(body: Any) -> dict[str, Any]:
    if not isinstance(body, dict) or set(body) != {"sensor"} or not isinstance(body["sensor"], str):
        raise HttpError(400, 'expected {"sensor": "ID"}')
    return {"sensor": body["sensor"]}


class MonitorHttpServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 32

    def __init__(self, address: tuple[str, int], hub: Hub, *, key: str | None, max_seconds: float) -> None:
        self.hub = hub
        self.key = key
        self.max_seconds = max_seconds
        self.streams = threading.BoundedSemaphore(MAX_STREAMS)
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        super().__init__(address, MonitorHandler)


class MonitorHandler(BaseHTTPRequestHandler):
    server: MonitorHttpServer
    protocol_version = "HTTP/1.1"
    server_version = "KuatroMonitor/1"
    timeout = 30  # a client that stops reading or sending is dropped, its thread freed

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (the base's name)
        log.debug("%s %s", self.address_string(), format % args)

    # ------------------------------------------------------------------ plumbing

    def _send(self, status: int, body: bytes, content_type: str, extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def _authorised(self, query: dict[str, list[str]]) -> bool:
        key = self.server.key
        if key is None:
            return True
        given = self.headers.get("X-Kuatro-Key")
        auth = self.headers.get("Authorization", "")
        if given is None and auth.startswith("Bearer "):
            given = auth[len("Bearer ") :]
        if given is None and query.get("key"):
            given = query["key"][0]
        return given is not None and hmac.compare_digest(given.encode(), key.encode())

    def _route(self, method: str) -> None:
        try:
            url = urlsplit(self.path)
            query = parse_qs(url.query, max_num_fields=10)
        except ValueError:
            self.close_connection = True
            return self._error(400, "bad request line")
        if not self._authorised(query):
            self.close_connection = True
            return self._error(401, "this monitor needs the installation's key (X-Kuatro-Key header or ?key=)")
        try:
            if method in ("GET", "HEAD"):
                self._get(url.path)
            elif method == "POST":
                self._post(url.path)
            else:
                raise HttpError(405, f"method {method} not allowed")
        except HttpError as e:
            self.close_connection = self.close_connection or e.status >= 400
            self._error(e.status, str(e))
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
        except Exception:  # a bug here must answer 500 and leave the server running
            log.exception("monitor: %s %s failed", method, self.path[:200])
            self.close_connection = True
            try:
                self._error(500, "internal error (see the server's log)")
            except OSError:
                pass

    def do_GET(self) -> None:
        self._route("GET")

    def do_HEAD(self) -> None:
        self._route("HEAD")

    def do_POST(self) -> None:
        self._route("POST")

    def do_PUT(self) -> None:
        self._route("PUT")

    def do_DELETE(self) -> None:
        self._route("DELETE")

    # ------------------------------------------------------------------ GET

    def _get(self, path: str) -> None:
        if path in ("/", "/index.html"):
            return self._static("index.html")
        if path.startswith("/static/"):
            return self._static(path[len("/static/") :])
        if path == "/api/state":
            _, body = self.server.hub.latest()
            return self._send(200, body, "application/json")
        if path == "/events":
            return self._events()
        if path.startswith("/api/"):
            raise HttpError(
                405 if path in POSTS else 404, f"{path}: use POST" if path in POSTS else f"no such endpoint {path}"
            )
        raise HttpError(404, f"no such page {path[:100]}")

    def _static(self, name: str) -> None:
        if name not in STATIC:  # a fixed list: no path ever reaches the file system
            raise HttpError(404, f"no such file {name[:100]}")
        body = resources.files("kuatro.plugins.views.monitor").joinpath("static", name).read_bytes()
        if name == "index.html":
            # The page's own files and API calls carry the key the page was opened with.
            q = "" if self.server.key is None else "?key=" + html.escape(quote(self.server.key, safe=""))
            body = body.replace(b"__KEY_QUERY__", q.encode())
        self._send(200, body, STATIC[name])

    def _events(self) -> None:
        if not self.server.streams.acquire(blocking=False):
            raise HttpError(503, f"at most {MAX_STREAMS} open event streams")
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Accel-Buffering", "no")
            self.end_headers()
            self.close_connection = True  # the stream ends with the connection
            hub = self.server.hub
            seq, body = hub.latest()
            self.wfile.write(b"retry: 1000\ndata: " + body + b"\n\n")
            self.wfile.flush()
            while not hub.closed:
                newer = hub.wait_newer(seq, KEEPALIVE_S)
                if newer is None:
                    if hub.closed:
                        break
                    self.wfile.write(b": keep-alive\n\n")
                else:
                    seq, body = newer
                    # The newest snapshot only: while this write waits on a slow reader, the
                    # loop goes on publishing and the snapshots in between are skipped.
                    self.wfile.write(b"data: " + body + b"\n\n")
                self.wfile.flush()
        finally:
            self.server.streams.release()

    # ------------------------------------------------------------------ POST

    def _body(self) -> Any:
        if self.headers.get("Transfer-Encoding"):
            raise HttpError(411, "send a Content-Length, not a chunked body")
        text = self.headers.get("Content-Length", "0")
        if not text.isdigit():
            raise HttpError(400, "bad Content-Length")
        n = int(text)
        if n > MAX_BODY:
            self.close_connection = True
            raise HttpError(413, f"body too large ({n} bytes; at most {MAX_BODY})")
        raw = self.rfile.read(n) if n else b""
        if len(raw) < n:
            self.close_connection = True
            raise HttpError(400, "body shorter than its Content-Length")
        if not raw.strip():
            return None
        ctype = self.headers.get("Content-Type", "application/json").split(";")[0].strip().lower()
        if ctype not in ("application/json", "text/plain"):
            raise HttpError(415, "send JSON (Content-Type: application/json)")
        try:
            return json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError, RecursionError) as e:
            raise HttpError(400, f"body is not JSON: {str(e)[:100]}") from None

    def _post(self, path: str) -> None:
        check = POSTS.get(path)
        if check is None:
            raise HttpError(405 if path in ("/", "/api/state", "/events") else 404, f"no such endpoint {path[:100]}")
        payload = check(self._body(), self.server.max_seconds)
        kinds = {"/api/calibration/save": "save", "/api/recalibration/accept": "accept-recalibration"}
        future = self.server.hub.ask(kinds.get(path, path.rsplit("/", 1)[-1]), payload)
        wait = CALIBRATE_WAIT_S if path == "/api/calibrate" else LOOP_WAIT_S
        try:
            status, body = future.result(timeout=wait)
        except FutureTimeout:
            future.cancel()
            raise HttpError(503, "the show's loop did not answer in time") from None
        self._json(status, body)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


POSTS: dict[str, Callable[[Any, float], dict[str, Any]]] = {
    "/api/calibrate": check_calibrate,
    "/api/calibration/save": lambda body, _: check_empty(body),
    "/api/calibration/discard": lambda body, _: check_empty(body),
    "/api/recalibration": lambda body, _: check_recalibration(body),
    "/api/recalibration/accept": lambda body, _: check_accept(body),
}


def start_server(host: str, port: int, hub: Hub, *, key: str | None, max_seconds: float) -> MonitorHttpServer:
    """Bind and serve in a daemon thread. Beyond loopback a key is required (SPEC §9)."""
    if not is_loopback(host) and not key:
        raise ConfigError(
            f"--monitor {host}:{port} listens beyond loopback: give the installation's key "
            "(key: in the installation file, or --key)"
        )
    try:
        httpd = MonitorHttpServer((host, port), hub, key=key or None, max_seconds=max_seconds)
    except OSError as e:
        raise ConfigError(f"--monitor {host}:{port}: cannot listen: {e.strerror or e}") from e
    threading.Thread(
        target=httpd.serve_forever, kwargs={"poll_interval": 0.2}, name="kuatro-monitor-http", daemon=True
    ).start()
    return httpd
