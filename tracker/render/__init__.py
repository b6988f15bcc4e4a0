"""Synthetic renderer: a scene of cameras, structure, panel and targets → videos + ground truth.

``standard_trial(size)`` builds the demo scene (``multi_camera_trial(n, size)`` the same
filmed by 2–6 cameras), ``render_trial(scene, folder)``
writes ``cam1.mkv``, ``cam2.mkv`` … and ``truth.npz`` / ``truth.json``, and
``load_truth(folder)`` reads the truth back. ``realistic_trial(seed, size)``
builds the same trial filmed in a lab room (photographs on the walls,
clutter, limbs, fuzzy pom-poms, flicker, noise, MJPEG) and
``render_realistic_trial(scene, folder)`` renders it with the same truth. ``draw_spots`` draws soft round
spots at sub-pixel positions (also used by tests of the detectors).
"""

from tracker.render.cameras import CoefficientCamera, PinholeCamera, look_at
from tracker.render.realistic import RealisticScene, realistic_trial, render_realistic_trial
from tracker.render.multi import MAX_CAMERAS, MIN_CAMERAS, check_camera_count, multi_camera_trial
from tracker.render.motion import RigidBody, Target, Trajectory, target_positions
from tracker.render.scene import CameraSetup, Decoy, Occlusion, Scene
from tracker.render.spots import draw_spots
from tracker.render.standard import standard_trial
from tracker.render.trial import render_camera, render_trial
from tracker.render.truth import CameraTruth, TrialTruth, load_truth

__all__ = [
    "CameraSetup",
    "CameraTruth",
    "CoefficientCamera",
    "Decoy",
    "MAX_CAMERAS",
    "MIN_CAMERAS",
    "Occlusion",
    "PinholeCamera",
    "RealisticScene",
    "RigidBody",
    "Scene",
    "Target",
    "Trajectory",
    "TrialTruth",
    "check_camera_count",
    "draw_spots",
    "load_truth",
    "look_at",
    "multi_camera_trial",
    "realistic_trial",
    "render_realistic_trial",
    "render_camera",
    "render_trial",
    "standard_trial",
    "target_positions",
]
