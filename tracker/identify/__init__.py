"""Calibration frames: the static bead constellation and which bead is which.

Each camera's video opens with the calibration structure standing still
(SPEC.md section 1). This package turns the blob detections of those frames
into control points:

* :func:`static_constellation` keeps the points that stay at the same place in
  most calibration frames and averages them (the static frames' mean is more
  precise than any single frame);
* :func:`count_static_frames` says how many leading frames show that same
  constellation (where the calibration sequence ends when the clock does not
  jump), robust to clutter that comes and goes;
* :func:`bead_likeness` scores each static point by what the structure's
  beads share (presence, one size, brightness), so that in a room the least
  bead-like are set aside first;
* :func:`identify_control_points` decides, with no help, which image point is
  which structure point, by weighing every plausible assignment by the DLT
  reprojection residual it leaves, and refuses with a
  :class:`~solver.errors.CalibrationError` naming the candidates when no
  assignment is a clear winner; with six or more beads placed in the
  corrections file it calibrates from them without a search.

Pixel coordinates follow SPEC.md section 2: ``u`` to the right, ``v`` down,
the centre of the top-left pixel at ``(0, 0)``. Object coordinates are in the
structure's frame and unit (cm for the default structure).

The search (see ``docs/control-points.md`` for the reasoning and the figures):

1. *Hypotheses.* A few well-spread 4-subsets of the image points are each
   paired with every ordered 4-tuple of non-coplanar structure points
   (12 * 11 * 10 * 9 = 11880 for the default structure). Four correspondences
   fix an affine camera (8 degrees of freedom) exactly; all hypotheses of a
   subset are solved at once from precomputed inverses of the (H, 4, 4)
   homogeneous structure tuples, and scored by the truncated squared distance
   of every projected structure point to its nearest image point. In a
   cluttered image, hypotheses also come from its densest neighbourhoods.
2. *Refinement.* The best hypotheses are matched (Hungarian method with a
   gate, unmatched beads and spurious image points allowed), then refined by a
   batched DLT (equation (2) on normalised coordinates) on the matched points,
   re-projected and re-matched with a shrinking gate. Each fit leaves out the
   matches that are not distinct (two beads close in the image) and those
   whose leave-one-out residual stands out, so one swapped pair cannot pull
   the camera into a wrong local minimum. Then the best candidates are
   *grown*: each unmatched structure point is tried on its nearest free image
   point within a wide reach and refitted, twice, since a DLT fitted to 7 or
   8 points can predict a further bead tens of pixels off.
3. *Decision.* Each refined assignment is scored by the MSAC cost
   ``sum_j min(r_j^2, g^2)`` over all structure points (an unmatched point
   costs ``g^2``), with ``g`` the final gate. Mirror-image cameras (a
   left-handed ``P``, which a DLT fits as well as the real one because a
   reflection of the structure is an affine map) are rejected by cheirality.
   The winner must leave a small RMS and the best conflicting assignment must
   leave ``min_ratio`` times more; failing only that, the same rule is
   applied with every candidate refitted without its worst point (one bead
   detected a few pixels off).
"""


from tracker.identify.candidates import bead_likeness
from tracker.identify.identify import identify_control_points
from tracker.identify.results import Candidate, Identification
from tracker.identify.static import (
    StaticConstellation,
    count_static_frames,
    static_constellation,
)

__all__ = [
    "StaticConstellation",
    "static_constellation",
    "count_static_frames",
    "Candidate",
    "Identification",
    "identify_control_points",
    "bead_likeness",
]
