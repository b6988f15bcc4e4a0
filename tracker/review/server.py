"""The review page's HTTP server: 127.0.0.1 only, one random token per run.

Routes (every one needs the token, as ``?token=`` or the ``X-Review-Token``
header, and a ``Host`` of 127.0.0.1 or localhost: 403 otherwise)::

    GET  /                      the page
    GET  /static/<file>         its script and style (shipped in the package)
    GET  /api/trial             cameras, times, tracks, control points, 3D residuals, warnings
    GET  /api/frame?camera=&n=  frame n of a camera: its grey bytes, row by row (H × W)
    GET  /api/overlay?camera=&n=  its blobs and 3D reprojections
    GET  /api/epipolar?camera=&u=&v=  epipolar lines in the other cameras
    GET  /api/corrections       the corrections file's rows
    POST /api/edit              {"client", "op": "place"|"hide"|"remove", "camera", "frame", "target", "u", "v", "snap"}
    POST /api/undo              {"client"}: that tab's last edit, put back
    POST /api/rerun             process again with the corrections; what changed

Anything else is 404; a malformed request is 400 and changes nothing.
"""

from __future__ import annotations

import hmac
import json
import logging
import math
import secrets
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from solver.errors import Cine3dError
from tracker.review.editing import EditError, Row, snap_to_blob

__all__ = ["ReviewApp", "make_server", "SNAP_RADIUS_PX"]

log = logging.getLogger(__name__)

SNAP_RADIUS_PX = 4.0
"""A click this close to a detected blob's centroid takes the centroid."""

_STATIC = {"app.js": "text/javascript; charset=utf-8", "view.js": "text/javascript; charset=utf-8",
           "app.css": "text/css; charset=utf-8"}
_MAX_BODY = 1 << 16


class BadRequest(Exception):
    """A request the page would never send: 400, nothing changed."""


class ReviewApp:
    """What the server serves: the trial, its frames, the corrections editor and re-runs.

    Parameters
    ----------
    trial : ReviewTrial
    sources : dict of str -> FrameSource
    editor : CorrectionsEditor
    rerun : callable
        ``rerun() -> dict``: process the folder again with the corrections
        and return what changed (see :mod:`tracker.review.changes`).
    token : str, optional
        Default: 32 random URL-safe characters.
    """

    def __init__(self, trial, sources, editor, rerun, token: str | None = None) -> None:
        self.trial = trial
        self.sources = sources
        self.editor = editor
        self._rerun = rerun
        self.token = token or secrets.token_urlsafe(24)
        self._history: dict[str, list[tuple[str, int, str, Row | None]]] = {}
        self._lock = threading.Lock()  # the trial while it is re-read

    # --- parameters ------------------------------------------------------
    def _camera(self, query: dict) -> str:
        camera = query.get("camera")
        if camera not in self.sources:
            raise BadRequest(f"camera {camera!r} is not one of {', '.join(self.sources)}")
        return camera

    @staticmethod
    def _number(query: dict, key: str, kind=float):
        try:
            value = kind(query[key])
        except (KeyError, TypeError, ValueError):
            raise BadRequest(f"{key} must be a number") from None
        if kind is float and not math.isfinite(value):
            raise BadRequest(f"{key} must be finite")
        return value

    def _frame(self, query: dict, camera: str) -> int:
        n = self._number(query, "n" if "n" in query else "frame", int)
        if not 0 <= n < self.sources[camera].n_frames:
            raise BadRequest(f"frame {n} is outside 0..{self.sources[camera].n_frames - 1}")
        return n

    # --- GET -------------------------------------------------------------
    def frame_bytes(self, query: dict) -> bytes:
        """The frame's grey levels as they are, row by row: ``uint8 (H, W)`` bytes.

        Not PNG: encoding a 1280 × 1024 frame costs 80–130 ms, more than
        decoding it, while the raw bytes cross the loopback in a millisecond
        and the page turns them into pixels itself. Lossless either way.
        """
        camera = self._camera(query)
        return self.sources[camera].frame(self._frame(query, camera)).tobytes()

    def overlay(self, query: dict) -> dict:
        camera = self._camera(query)
        with self._lock:
            return self.trial.overlay(camera, self._frame(query, camera))

    def epipolar(self, query: dict) -> dict:
        camera = self._camera(query)
        with self._lock:
            return self.trial.epipolar(camera, self._number(query, "u"), self._number(query, "v"))

    def summary(self) -> dict:
        with self._lock:
            out = self.trial.summary()
        out["corrections"] = self.corrections()
        out["corrections_file"] = str(self.editor.path)
        out["snap_radius_px"] = SNAP_RADIUS_PX
        return out

    def corrections(self) -> list[dict]:
        return [row.as_dict() for row in self.editor.rows()]

    # --- POST ------------------------------------------------------------
    def edit(self, body: dict) -> dict:
        """Place, hide or remove one camera/frame/target, remembered for the tab's undo."""
        op, client = body.get("op"), body.get("client")
        if op not in ("place", "hide", "remove") or not isinstance(client, str) or not client:
            raise BadRequest("op must be place, hide or remove, with a client id")
        camera = self._camera(body)
        frame = body.get("frame")
        target = body.get("target")
        if not isinstance(frame, int) or isinstance(frame, bool):
            raise BadRequest("frame must be an integer")
        snapped = False
        try:
            if op == "remove":
                previous = self.editor.remove(camera, frame, target)
                row = None
            else:
                uv = None
                if op == "place":
                    uv = (self._number(body, "u"), self._number(body, "v"))
                    if body.get("snap", True):
                        uv, snapped = snap_to_blob(uv, self.trial.blobs(camera, frame), SNAP_RADIUS_PX)
                row = Row(camera, frame, target, uv)
                previous = self.editor.set(row)
        except EditError as error:
            raise BadRequest(str(error)) from None
        self._history.setdefault(client, []).append((camera, frame, target, previous))
        return {"row": None if row is None else row.as_dict(), "snapped": snapped,
                "corrections": self.corrections()}

    def undo(self, body: dict) -> dict:
        client = body.get("client")
        history = self._history.get(client) if isinstance(client, str) else None
        if not history:
            return {"undone": None, "corrections": self.corrections()}
        camera, frame, target, previous = history.pop()
        self.editor.restore(camera, frame, target, previous)
        return {"undone": {"camera": camera, "frame": frame, "target": target},
                "corrections": self.corrections()}

    def rerun(self) -> dict:
        with self._lock:
            return self._rerun()

    # --- routing ---------------------------------------------------------
    def index_html(self) -> bytes:
        page = resources.files("tracker.review").joinpath("static/index.html").read_text(encoding="utf-8")
        return page.replace("{{TOKEN}}", self.token).encode("utf-8")

    def static(self, name: str) -> bytes:
        return resources.files("tracker.review").joinpath(f"static/{name}").read_bytes()

    def allowed(self, query: dict, headers) -> bool:
        given = query.get("token") or headers.get("X-Review-Token") or ""
        return hmac.compare_digest(given.encode(), self.token.encode())


def _host_ok(host: str | None, port: int) -> bool:
    """Only the loopback names: a page elsewhere that rebinds its DNS to 127.0.0.1 is refused."""
    return host in (f"127.0.0.1:{port}", f"localhost:{port}")


class _Handler(BaseHTTPRequestHandler):
    server_version = "cine3d-review"
    app: ReviewApp  # set on the subclass made by make_server

    def log_message(self, format, *args) -> None:  # noqa: A002 (the base class's name)
        log.debug("%s %s", self.address_string(), format % args)

    def _send(self, status: int, body: bytes, kind: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", "default-src 'self'")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, value) -> None:
        self._send(status, json.dumps(value, allow_nan=False).encode("utf-8"), "application/json")

    def _error(self, status: HTTPStatus, message: str = "") -> None:
        self._json(status, {"error": message or status.phrase})

    def _parse(self) -> tuple[str, dict] | None:
        url = urlsplit(self.path)
        query = {k: v[-1] for k, v in parse_qs(url.query).items()}
        if not _host_ok(self.headers.get("Host"), self.server.server_address[1]) or not self.app.allowed(query, self.headers):
            self._error(HTTPStatus.FORBIDDEN, "open the address cine3d review printed, with its token")
            return None
        return url.path, query

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        parsed = self._parse()
        if parsed is None:
            return
        path, query = parsed
        app = self.app
        try:
            if path == "/":
                self._send(200, app.index_html(), "text/html; charset=utf-8")
            elif path.startswith("/static/") and path[len("/static/"):] in _STATIC:
                name = path[len("/static/"):]
                self._send(200, app.static(name), _STATIC[name])
            elif path == "/api/trial":
                self._json(200, app.summary())
            elif path == "/api/frame":
                self._send(200, app.frame_bytes(query), "application/octet-stream")
            elif path == "/api/overlay":
                self._json(200, app.overlay(query))
            elif path == "/api/epipolar":
                self._json(200, app.epipolar(query))
            elif path == "/api/corrections":
                self._json(200, app.corrections())
            else:
                self._error(HTTPStatus.NOT_FOUND)
        except BadRequest as error:
            self._error(HTTPStatus.BAD_REQUEST, str(error))
        except Cine3dError as error:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, str(error))

    def do_POST(self) -> None:  # noqa: N802
        parsed = self._parse()
        if parsed is None:
            return
        path, _ = parsed
        routes = {"/api/edit": self.app.edit, "/api/undo": self.app.undo, "/api/rerun": lambda body: self.app.rerun()}
        if path not in routes:
            self._error(HTTPStatus.NOT_FOUND)
            return
        try:
            body = self._body()
            started = time.perf_counter()
            result = routes[path](body)
            log.debug("%s in %.3f s", path, time.perf_counter() - started)
            self._json(200, result)
        except BadRequest as error:
            self._error(HTTPStatus.BAD_REQUEST, str(error))
        except Cine3dError as error:
            self._error(HTTPStatus.UNPROCESSABLE_ENTITY, str(error))

    def _body(self) -> dict:
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            raise BadRequest("Content-Length is not a number") from None
        if not 0 <= length <= _MAX_BODY:
            raise BadRequest("request body too large")
        raw = self.rfile.read(length) if length else b"{}"
        try:
            body = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise BadRequest("the body is not JSON") from None
        if not isinstance(body, dict):
            raise BadRequest("the body must be a JSON object")
        return body


def make_server(app: ReviewApp, port: int = 0) -> ThreadingHTTPServer:
    """An HTTP server for ``app`` on 127.0.0.1 (``port`` 0: a free one); not yet serving.

    Raises
    ------
    OSError
        The port cannot be bound (e.g. in use).
    """
    handler = type("ReviewHandler", (_Handler,), {"app": app})
    server = ThreadingHTTPServer(("127.0.0.1", port), handler)
    server.daemon_threads = True
    return server
