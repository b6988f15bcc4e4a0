"""Robust scale of noisy samples.

The median absolute deviation (MAD) of normally distributed samples is
``0.6745 σ``; :data:`MAD_TO_SIGMA` turns one into the other, so a robust
noise estimate reads in the same unit as a standard deviation while one
outlier in ten moves it little.
"""

from __future__ import annotations

__all__ = ["MAD_TO_SIGMA"]

MAD_TO_SIGMA = 1.4826
"""σ of a normal distribution per unit of its median absolute deviation (1 / Φ⁻¹(3/4))."""
