"""Bright-blob detection with subpixel centroids: targets and calibration beads."""

from .measure import BlobParams, Blobs, detect_blobs, detect_blobs_batch

__all__ = ["BlobParams", "Blobs", "detect_blobs", "detect_blobs_batch"]
