"""``cine3d review DIR``: check the folder, open everything, serve until Ctrl-C.

Everything that can be wrong with the input is checked before the server
starts and before anything is written: the folder (:func:`read_run_record`),
its videos (:func:`check_videos` and every video's frame count against its
scan), the corrections file (it parses and can be written) and the port.
"""

from __future__ import annotations

import contextlib
import logging
import time
import webbrowser
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tracker.review.changes import compare, snapshot
from tracker.review.editing import CorrectionsEditor
from tracker.review.frames import FrameSource
from tracker.review.model import ReviewTrial
from tracker.review.record import ReviewError, check_videos, load_scans, process_options, read_run_record
from tracker.review.server import ReviewApp, make_server

__all__ = ["Review", "open_review", "serve_review"]

log = logging.getLogger(__name__)


@dataclass
class Review:
    """An opened review: the app and its server (bound, not yet serving).

    Attributes
    ----------
    app : ReviewApp
    server : ThreadingHTTPServer
    url : str
        ``http://127.0.0.1:PORT/?token=TOKEN``.
    """

    app: ReviewApp
    server: object
    url: str
    _stack: contextlib.ExitStack

    def close(self) -> None:
        """Stop serving (if it is), free the port, the decoders and the workers."""
        self.server.server_close()
        self._stack.close()


def _sources(record, stack: contextlib.ExitStack, scans) -> dict[str, FrameSource]:
    sources = {}
    for camera in record.cameras:
        source = stack.enter_context(FrameSource(camera.video))
        expected = scans[camera.name].n_frames
        if source.n_frames != expected:
            raise ReviewError(f"{camera.video} (camera {camera.name}) has {source.n_frames} frames, the run scanned "
                              f"{expected}; it changed since the run: run cine3d process on the videos again")
        sources[camera.name] = source
    return sources


class _Rerun:
    """``process`` again on the folder with the corrections; keeps one worker pool for every re-run."""

    def __init__(self, record, corrections: Path, trial: ReviewTrial, stack: contextlib.ExitStack) -> None:
        self.record, self.corrections, self.trial, self.stack = record, corrections, trial, stack
        self.pool = None
        self.started = False

    def __call__(self) -> dict:
        from tracker.pipeline.process import run_process
        from tracker.pipeline.pool import camera_pool
        from tracker.trial import TrialFolder

        if not self.started:
            self.pool = self.stack.enter_context(camera_pool(len(self.record.cameras)))
            self.started = True
        before = snapshot(self.trial)
        started = time.perf_counter()
        options = process_options(self.record, self.corrections)
        run_process(options, TrialFolder(self.record.folder), pool=self.pool)
        seconds = time.perf_counter() - started
        self.trial.reload()
        changes = compare(before, snapshot(self.trial))
        log.info("re-run in %.2f s: %d warning(s) gone, %d new", seconds,
                 len(changes["warnings_gone"]), len(changes["warnings_new"]))
        return {"seconds": round(seconds, 3), **changes}


def open_review(folder: Path, *, port: int = 0, corrections: Path | None = None, token: str | None = None) -> Review:
    """Check ``folder`` and bind the server; nothing is written.

    Parameters
    ----------
    folder : Path
        A ``cine3d process`` output folder.
    port : int
        0: a free port.
    corrections : Path, optional
        The corrections file to edit; default: the run's own, else
        ``folder/corrections.csv`` (made on the first edit).
    token : str, optional
        Default: a random one.

    Raises
    ------
    ReviewError, CorrectionsError, OutputError, VideoError
        One line saying what is wrong and what to do.
    """
    folder = Path(folder)
    if not 0 <= int(port) <= 65535:
        raise ReviewError(f"--port {port} is not a port (1–65535); give another, or none for a free one")
    record = read_run_record(folder)
    check_videos(record)
    stack = contextlib.ExitStack()
    try:
        path = Path(corrections) if corrections else (record.corrections or folder / "corrections.csv")
        path = path.resolve()  # the manifest of a re-run records it absolute
        scans = load_scans(record)
        sources = _sources(record, stack, scans)
        trial = ReviewTrial(record, scans, [s.n_frames for s in sources.values()])
        editor = CorrectionsEditor(path, record.names, [s.n_frames for s in sources.values()],
                                   [(s.width, s.height) for s in sources.values()])
        app = ReviewApp(trial, sources, editor, _Rerun(record, path, trial, stack), token=token)
        try:
            server = make_server(app, port)
        except OSError as err:
            raise ReviewError(f"cannot listen on 127.0.0.1:{port}: {err.strerror}; "
                              "give another --port, or none for a free one") from None
    except BaseException:
        stack.close()
        raise
    url = f"http://127.0.0.1:{server.server_address[1]}/?token={app.token}"
    return Review(app, server, url, stack)


def serve_review(folder: Path, *, port: int = 0, corrections: Path | None = None, browser: bool = True,
                 say: Callable[[str], None] | None = None) -> int:
    """``cine3d review``: print the address, open the browser, serve until Ctrl-C; exit status 0."""
    say = say or (lambda text: print(text, flush=True))  # flushed: a script reading the address must not wait
    review = open_review(folder, port=port, corrections=corrections)
    try:
        say(f"review: {review.url}")
        if browser:
            webbrowser.open(review.url)
        review.server.serve_forever()
    except KeyboardInterrupt:  # Ctrl-C is how a person stops it: a clean stop, status 0
        log.info("review stopped")
    finally:
        review.close()
    return 0
