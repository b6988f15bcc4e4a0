"""``cine3d review``: a local page to see what the tracker decided, fix it with a click, re-run.

See ``docs/review.md``. The parts: :mod:`~tracker.review.record` (what the
output folder says about its run), :mod:`~tracker.review.frames` (exact
frames on demand), :mod:`~tracker.review.model` (the trial as the page sees
it), :mod:`~tracker.review.editing` (the corrections file, one row at a
time), :mod:`~tracker.review.changes` (what a re-run changed),
:mod:`~tracker.review.server` (HTTP) and :mod:`~tracker.review.run` (the
command's stage). The page itself is plain JavaScript and CSS in
``static/``, shipped with the package.
"""

__all__ = ["open_review", "serve_review"]


def __getattr__(name: str):
    if name in __all__:
        from tracker.review import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
