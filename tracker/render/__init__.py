"""Synthetic renderer: a scene of cameras, structure, panel and targets → videos + truth."""

from tracker.render.spots import draw_spots

__all__ = ["draw_spots"]
