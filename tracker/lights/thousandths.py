"""The thousandths column of a stack of frames: its run of lit lamps, the exposure, the phase.

Owns the finest column's arithmetic for :mod:`tracker.lights.decode`: which
lamps make each frame's run (compression residue left out,
:func:`thousandths_run`), the exposure its interior lamps give, and the
mid-exposure past the 10 ms boundary from its end lamps
(:func:`read_thousandths`). Fractions in, per-frame arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.lights.layout import N_ROWS

__all__ = ["Thousandths", "read_thousandths", "thousandths_run", "finite_or_zero"]

_FAINT_FRACTION = 0.03
"""A thousandths lamp lit for less of the exposure than this is believed only
where it continues the run (:func:`thousandths_run`): compression residue
(an unlit lamp a few grey levels high) reaches ~1.5 % of full brightness."""
_FULL_END_MS = 0.05
"""An end lamp of the bright thousandths run read within this of 1 ms is taken
as lit the whole millisecond, so a faint lamp beyond it may be light."""


@dataclass(frozen=True)
class Thousandths:
    """What a stack of frames' thousandths columns say (see :func:`read_thousandths`).

    Attributes
    ----------
    phase_ms : ndarray of shape (F,)
        Mid-exposure past the 10 ms boundary, ms, in [0, 10).
    used_ms : ndarray of shape (F,)
        Exposure the phase was computed with, ms (NaN where unknown).
    estimate_ms : ndarray of shape (F,)
        Exposure from the frame's interior lamps, ms; NaN under three lamps lit.
    n_lit : ndarray of shape (F,), int
        Lamps in the run.
    n_starts : ndarray of shape (F,), int
        Runs of lit lamps (1 for a readable frame).
    guessed : ndarray of shape (F,), bool
        Two lamps lit and no exposure known: the exposure is a bound.
    """

    phase_ms: np.ndarray
    used_ms: np.ndarray
    estimate_ms: np.ndarray
    n_lit: np.ndarray
    n_starts: np.ndarray
    guessed: np.ndarray


def read_thousandths(fractions: np.ndarray, given_ms: np.ndarray) -> Thousandths:
    """The thousandths run, the exposure and the mid-exposure phase of each frame.

    Parameters
    ----------
    fractions : ndarray of shape (F, 10)
        Thousandths lamps' lit fractions. Faint residue left out of the run
        (:func:`thousandths_run`) still counts in the misfit, not here.
    given_ms : ndarray of shape (F,)
        Exposure, ms; NaN where unknown.

    Returns
    -------
    Thousandths
    """
    frames = np.arange(fractions.shape[0])
    lit = thousandths_run(fractions, given_ms)
    thou = np.where(lit, fractions, 0.0)
    n_lit = lit.sum(axis=1)
    starts = lit & ~np.roll(lit, 1, axis=1)
    n_starts = starts.sum(axis=1)
    k0 = np.argmax(starts, axis=1)
    # All ten lit (exposure 9-10 ms): the run ends in the lamp before the one it
    # starts in, and those two are the adjacent pair lit least.
    all_lit = n_lit == 10
    pair_start = (np.argmin(thou + np.roll(thou, -1, axis=1), axis=1) + 1) % 10
    k0 = np.where(all_lit, pair_start, k0)
    n_starts = np.where(all_lit, 1, n_starts)
    f0 = thou[frames, k0]
    fn = thou[frames, (k0 + n_lit - 1) % 10]
    with np.errstate(all="ignore"):
        estimate_ms = np.where(n_lit >= 3, (n_lit - 2) / (thou.sum(axis=1) - f0 - fn), np.nan)
    # Two lamps and no exposure known: take the bound 1 / max(f) (exact when the
    # larger lamp was lit a whole millisecond).
    with np.errstate(all="ignore"):
        bound_ms = np.minimum(1.0 / np.maximum(f0, fn), 2.0)
    guessed = ~np.isfinite(given_ms) & (n_lit == 2)
    used_ms = np.where(np.isfinite(given_ms), given_ms, np.where(n_lit >= 3, estimate_ms, bound_ms))
    used_ms = np.where(n_lit == 1, finite_or_zero(given_ms), used_ms)
    e_ms = finite_or_zero(used_ms)
    # With the exposure known, interior lamps must read 1 / E: rescale the ends
    # by that (independent of the full level and of a lost faint end lamp).
    interior = thou.sum(axis=1) - f0 - fn
    with np.errstate(all="ignore"):
        scale = np.where(
            np.isfinite(given_ms) & (n_lit >= 3) & (interior > 0), (n_lit - 2) / (e_ms * interior), 1.0
        )
    phase_ms = _mid_exposure_ms(k0, n_lit, f0 * scale, fn * scale, e_ms)
    return Thousandths(phase_ms, used_ms, estimate_ms, n_lit, n_starts, guessed)


def _mid_exposure_ms(k0, n_lit, f0, fn, e_ms) -> np.ndarray:
    """Mid-exposure past the 10 ms boundary (F,), ms, from the run's end lamps.

    From the start lamp ``k0 + 1 - f0 E + E / 2`` and from the end lamp
    ``kn + fn E - E / 2``, averaged. An end lamp that reads like an interior
    one (lit 1 ms, within 0.03 ms) may have lost a faint neighbour below the
    threshold: then only the other end is used. One lamp lit: its middle.
    """
    from_start = k0 + 1.0 - f0 * e_ms + e_ms / 2.0
    from_end = k0 + n_lit - 1.0 + fn * e_ms - e_ms / 2.0
    full_start = np.abs(f0 * e_ms - 1.0) < 0.03
    full_end = np.abs(fn * e_ms - 1.0) < 0.03
    both = full_start == full_end
    phase_ms = np.where(both, 0.5 * (from_start + from_end), np.where(full_start, from_end, from_start))
    return np.where(n_lit == 1, k0 + 0.5, phase_ms) % 10.0


def finite_or_zero(x: np.ndarray) -> np.ndarray:
    """x with NaN and infinities replaced by 0."""
    return np.where(np.isfinite(x), x, 0.0)


def thousandths_run(thou: np.ndarray, given_ms: np.ndarray) -> np.ndarray:
    """The thousandths lamps (F, 10) that make each frame's run, compression residue left out.

    A lamp lit for ``_FAINT_FRACTION`` of the exposure or more is light:
    compression residue is a few grey levels (an H.264 decoder leaves an
    unlit lamp up to ~1.5 % of full brightness high where a neighbouring
    frame lit it). A fainter lamp is light only where light may be: just
    beyond an end of the bright run that was lit the whole millisecond
    (``1 / E`` within ``_FULL_END_MS``); elsewhere — apart from the run, or
    beyond an end lit part of its millisecond, where the exposure began or
    ended — it is residue. Where this cannot be told (a bright run of one
    lamp, or of two with the exposure unknown; bright lamps that are not one
    run: a reflection, another time's panel) every lit lamp counts.

    Parameters
    ----------
    thou : ndarray of shape (F, 10)
        Thousandths lamps' lit fractions (0 below the detection threshold).
    given_ms : ndarray of shape (F,)
        Exposure, ms; NaN where unknown (then the bright run's interior
        lamps, if any, tell it).

    Returns
    -------
    ndarray of shape (F, 10), bool
    """
    rows = np.arange(len(thou))
    lit = thou > 0
    bright = thou >= _FAINT_FRACTION
    starts = bright & ~np.roll(bright, 1, axis=1)
    n_bright = bright.sum(axis=1)
    k0 = np.argmax(starts, axis=1)
    kn = (k0 + n_bright - 1) % N_ROWS
    f0, fn = thou[rows, k0], thou[rows, kn]
    with np.errstate(all="ignore"):
        own_ms = (n_bright - 2) / (np.where(bright, thou, 0.0).sum(axis=1) - f0 - fn)
    e_ms = np.where(np.isfinite(given_ms), given_ms, np.where(n_bright >= 3, own_ms, np.nan))
    run = bright.copy()
    before, after = (k0 - 1) % N_ROWS, (kn + 1) % N_ROWS
    run[rows, before] |= lit[rows, before] & (np.abs(f0 * e_ms - 1.0) < _FULL_END_MS)
    run[rows, after] |= lit[rows, after] & (np.abs(fn * e_ms - 1.0) < _FULL_END_MS)
    decidable = (starts.sum(axis=1) == 1) & (n_bright >= 2) & (n_bright <= N_ROWS - 2) & np.isfinite(e_ms)
    return np.where(decidable[:, None], run, lit)
