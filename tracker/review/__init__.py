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

# The command's entry points (tracker.review.run: open_review, serve_review)
# are imported from their module, not with the package, so that importing one
# part (the record, the frames) does not bring the server.
__all__: list[str] = []
