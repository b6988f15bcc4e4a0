"""Control points from one camera's calibration frames: which bead is which.

Each camera's video opens with the calibration structure standing still
(SPEC.md section 1). This package turns the blob detections of those frames
into named control points and the DLT camera they imply:

* :func:`static_constellation`, :func:`count_static_frames` (``static.py``):
  the points that stay put, averaged, and how many leading frames show them;
* :func:`bead_likeness` (``candidates.py``): how much each static point looks
  like one of the structure's beads (presence, one size, brightness);
* :func:`identify_control_points` (``identify.py``): which image point is
  which structure point, with no help -- hypotheses (``hypotheses.py``),
  refinement (``refine.py``) and the decision with margins (``decide.py``) --
  or straight from six or more beads placed in the corrections file
  (``placed.py``); :class:`Identification` and :class:`Candidate`
  (``results.py``) are what it returns.

Contract: an identification is either accepted with a margin over every
conflicting assignment the search met, or refused with a
:class:`~solver.errors.CalibrationError` naming the camera, the frame and
the corrections-file rows that settle it; never a guess. The batched DLT the
search fits is :mod:`solver.dlt_batch`; the winner is refitted by
:func:`solver.dlt.calibrate_dlt`. The search, its decision rule and the
measured success rates are in ``docs/control-points.md``.

Pixel coordinates follow SPEC.md section 2: ``u`` to the right, ``v`` down,
the centre of the top-left pixel at ``(0, 0)``. Object coordinates are in the
structure's frame and unit (cm for the default structure).
"""

from tracker.identify.results import Candidate, Identification

# The search and its parts are imported from their modules, not with the
# package: they bring scipy.spatial and scipy.sparse, which a run that
# identifies nothing (every camera's identification cached) never needs —
# tracker.identify.identify: identify_control_points; tracker.identify.static:
# StaticConstellation, static_constellation, count_static_frames;
# tracker.identify.candidates: bead_likeness.
__all__ = ["Candidate", "Identification"]

