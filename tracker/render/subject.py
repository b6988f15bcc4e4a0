"""The subject of the realistic preset: bare shank and dark shoe, pom-pom targets, and an occluding leg.

Limbs and shoes are :class:`~tracker.render.raycast.Solid` s on the rigid
bodies of the trial; the targets' pom-poms sit *tangent* to the skin or
shoe (centre one radius out), so the solid never cuts a pom-pom seen from
any direction and a pom-pom is either wholly seen or (partly) hidden by
another part of the body — which the truth computes exactly
(:func:`target_visibility`).

A pom-pom is a sphere of fibres: lit from one side (wrapped Lambert: the
shadowed side keeps some light through the fibres), a fibre texture that
varies around its outline, and a fuzzy rim — its radius varies with the
angle ``θ`` around the line of sight by harmonics 2–7 only, so the fuzz
does not move its centroid (harmonic 1 would).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from tracker.render.raycast import Solid, fit_semi_axis, intersect, segment_blocked, solid_bounds

__all__ = ["PomPom", "subject_solids", "occluder_solids", "floor_shadows", "render_dynamic", "target_visibility"]

log = logging.getLogger(__name__)

SKIN_ALBEDO = 0.5
SHOE_ALBEDO = 0.07
SOLE_ALBEDO = 0.45
_RIM_POINTS = 8
_RIM_FRACTION = 0.97


@dataclass(frozen=True)
class PomPom:
    """How one target's pom-pom looks.

    Parameters
    ----------
    fuzz : ndarray of shape (6,)
        Relative amplitudes of the rim's harmonics 2–7.
    phases : ndarray of shape (6,)
        Their phases, rad.
    fibre_phase : ndarray of shape (3,)
        Phases of the fibre texture.
    albedo : float
        Reflectance of the fibres.
    """

    fuzz: np.ndarray
    phases: np.ndarray
    fibre_phase: np.ndarray
    albedo: float = 0.95

    @classmethod
    def random(cls, rng: np.random.Generator) -> "PomPom":
        """A pom-pom with random fuzz (≈ 8 % rim variation) and fibres."""
        return cls(rng.uniform(0.02, 0.06, 6), rng.uniform(0, 2 * np.pi, 6), rng.uniform(0, 2 * np.pi, 3), float(rng.uniform(0.88, 0.97)))


@functools.lru_cache(maxsize=8)
def subject_solids(targets, foot: str = "foot", shank: str = "shank") -> tuple[Solid, ...]:
    """Shank, calf, knee, shorts, shoe, sole and shoe collar sized so that the standard targets sit tangent on them.

    Parameters
    ----------
    targets : tuple of Target
        The six targets A–F of :func:`tracker.render.standard.standard_trial`
        (A, B, C on the foot; D, E, F on the shank).

    Returns
    -------
    tuple of Solid
    """
    by_name = {t.name: t for t in targets}
    r = {n: t.diameter_cm / 2.0 for n, t in by_name.items()}
    a, b, c = (np.asarray(by_name[n].local, float) for n in "ABC")
    d, f = (np.asarray(by_name[n].local, float) for n in "DF")
    # Shank: elliptic cylinder on the tibial axis; D, E on its posterior skin, F on the lateral.
    shank_ax = (-d[0] - r["D"], f[1] - r["F"], 1.0)
    shoe_centre = np.array([5.0, 0.0, a[2]])
    shoe_semi = [shoe_centre[0] - a[0] - r["A"], 3.0, 3.6]
    shoe_semi[1] = fit_semi_axis(c, shoe_centre, shoe_semi, 1, r["C"])
    collar_centre = np.array([b[0] + 4.5, 0.0, b[2]])
    collar_semi = [1.0, shoe_semi[1] * 0.92, 5.0]
    collar_semi[0] = fit_semi_axis(b, collar_centre, collar_semi, 0, r["B"])
    return (
        Solid(shank, "cylinder", (0.0, 0.0, 0.0), shank_ax, (1.0, 30.0), SKIN_ALBEDO, 0.06),
        Solid(shank, "ellipsoid", (0.6, 0.0, 33.0), (shank_ax[0] + 1.8, shank_ax[1] + 1.6, 14.5), albedo=SKIN_ALBEDO, texture=0.06),
        Solid(shank, "ellipsoid", (0.8, 0.0, 47.0), (shank_ax[0] + 2.2, shank_ax[1] + 2.4, 6.0), albedo=SKIN_ALBEDO, texture=0.06),
        Solid(shank, "cylinder", (1.0, 0.0, 0.0), (shank_ax[0] + 3.6, shank_ax[1] + 3.4, 1.0), (48.0, 100.0), 0.16, 0.08),  # dark shorts
        Solid(foot, "ellipsoid", tuple(shoe_centre), tuple(shoe_semi), albedo=SHOE_ALBEDO, texture=0.25),
        Solid(foot, "ellipsoid", (shoe_centre[0], 0.0, shoe_centre[2] - 2.9), (shoe_semi[0] + 0.3, shoe_semi[1] + 0.25, 1.1), albedo=SOLE_ALBEDO, texture=0.1),
        Solid(foot, "ellipsoid", tuple(collar_centre), tuple(collar_semi), albedo=SHOE_ALBEDO, texture=0.25),
    )


def occluder_solids(body: str) -> tuple[Solid, ...]:
    """A second, bare leg with a dark shoe on a body whose origin is its ankle (z up the leg)."""
    return (
        Solid(body, "cylinder", (0.0, 0.0, 0.0), (3.6, 3.0, 1.0), (1.0, 30.0), SKIN_ALBEDO * 0.9, 0.06),
        Solid(body, "ellipsoid", (0.6, 0.0, 33.0), (5.4, 4.6, 14.5), albedo=SKIN_ALBEDO * 0.9, texture=0.06),
        Solid(body, "ellipsoid", (0.8, 0.0, 47.0), (5.8, 5.4, 6.0), albedo=SKIN_ALBEDO * 0.9, texture=0.06),
        Solid(body, "cylinder", (1.0, 0.0, 0.0), (7.2, 6.4, 1.0), (48.0, 100.0), 0.16, 0.08),
        Solid(body, "ellipsoid", (5.0, 0.0, -6.0), (12.0, 4.3, 3.8), albedo=SHOE_ALBEDO, texture=0.25),
        Solid(body, "ellipsoid", (5.0, 0.0, -9.0), (12.3, 4.55, 1.1), albedo=SOLE_ALBEDO, texture=0.1),
        Solid(body, "ellipsoid", (-2.0, 0.0, -1.5), (4.5, 4.0, 5.0), albedo=SHOE_ALBEDO, texture=0.25),
    )


def floor_shadows(image, floor_xy, model, solids, poses, floor_z: float) -> None:
    """Darken the floor under each shoe in place: a soft elliptical shadow, fainter and wider with height.

    Parameters
    ----------
    image : ndarray of shape (H, W), float32
    floor_xy : ndarray of shape (H, W, 2)
        Floor point seen at each pixel, cm (NaN where the floor is not seen).
    model : camera model
    solids : sequence of Solid
        The shoes are the ellipsoids longer than 8 cm with :data:`SHOE_ALBEDO`.
    poses : dict
        ``{body: (R, p)}`` at the instant.
    floor_z : float
        cm.
    """
    height, width = image.shape
    for solid in solids:
        if solid.kind != "ellipsoid" or solid.albedo != SHOE_ALBEDO or solid.semi_axes[0] < 8.0:
            continue
        rotation, translation = poses[solid.body]
        centre = rotation @ np.asarray(solid.centre) + translation
        lift = max(float(centre[2] - solid.semi_axes[2] - floor_z), 0.0)
        along = rotation[:2, 0] / max(np.linalg.norm(rotation[:2, 0]), 1e-9)
        across = np.array([-along[1], along[0]])
        size = np.array(solid.semi_axes[:2]) + 0.35 * lift + 1.5
        corners = [centre[:2] + 2.5 * (a * size[0] * along + b * size[1] * across) for a in (-1, 1) for b in (-1, 1)]
        uv = model.project(np.column_stack([corners, np.full(4, floor_z)]))
        if not np.all(np.isfinite(uv)):
            continue
        u0, v0 = np.maximum(np.floor(uv.min(axis=0)).astype(int), 0)
        u1, v1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + 1, [width, height])
        if u0 >= u1 or v0 >= v1:
            continue
        offset = floor_xy[v0:v1, u0:u1] - centre[:2]
        q = (offset @ along / size[0]) ** 2 + (offset @ across / size[1]) ** 2
        strength = 0.6 * np.exp(-lift / 35.0)
        shade = 1.0 - strength * np.exp(-1.5 * np.nan_to_num(q, nan=np.inf))
        image[v0:v1, u0:u1] *= shade.astype(np.float32)


def _texture(points: np.ndarray, amplitude: float) -> np.ndarray:
    """Fine 3D texture (pores, fabric) at body-frame points (N, 3) cm: 1 ± ``amplitude``."""
    waves = np.array([[3.1, 1.7, 0.4], [-1.3, 2.9, 1.1], [0.7, -0.9, 3.7], [6.3, 4.1, -2.2]], dtype=np.float32)
    phase = points.astype(np.float32) @ waves.T
    return 1.0 + np.float32(amplitude / 2.0) * np.sin(phase).sum(axis=1)


def _box_in(box, window) -> tuple | None:
    """Slices of ``window`` (v0, v1, u0, u1) covered by an image box (u_min, v_min, u_max, v_max)."""
    v0, v1, u0, u1 = window
    if not np.all(np.isfinite(box)):
        return None
    a0, a1 = max(int(np.floor(box[1])) - 2, v0), min(int(np.ceil(box[3])) + 3, v1)
    b0, b1 = max(int(np.floor(box[0])) - 2, u0), min(int(np.ceil(box[2])) + 3, u1)
    if a0 >= a1 or b0 >= b1:
        return None
    return slice(a0 - v0, a1 - v0), slice(b0 - u0, b1 - u0)


def _shade_solids(solids, boxes, poses, origin, rays, light, value, depth) -> None:
    """Nearest solid along each ray of the window: its grey level into ``value``, distance into ``depth`` (in place)."""
    for solid, box in zip(solids, boxes):
        if box is None:
            continue
        rotation, translation = poses[solid.body]
        sub_rays = rays[box].reshape(-1, 3)
        t, normal = intersect(solid, rotation, translation, origin, sub_rays)
        sub_depth = depth[box].reshape(-1)
        nearer = t < sub_depth
        if not nearer.any():
            continue
        hit = origin + t[nearer, None] * sub_rays[nearer]
        local = (hit - translation) @ rotation
        lambert = np.maximum(normal[nearer] @ light["direction"], 0.0)
        grey = solid.albedo * (light["ambient"] + light["key"] * lambert) * _texture(local, solid.texture)
        sub_value = value[box].reshape(-1)
        sub_value[nearer] = grey
        sub_depth[nearer] = t[nearer]
        value[box] = sub_value.reshape(value[box].shape)
        depth[box] = sub_depth.reshape(depth[box].shape)


def _pom_pom(centre, radius, look: PomPom, origin, rays, axes, light):
    """Coverage, grey level and distance of one pom-pom along rays (N, 3)."""
    w = (centre - origin).astype(np.float32)
    t_c = rays @ w
    offset = origin + t_c[:, None] * rays - centre  # ray's closest approach, cm
    b = np.linalg.norm(offset, axis=1)
    theta = np.arctan2(offset @ axes[1], offset @ axes[0])
    k = np.arange(2, 8, dtype=np.float32)
    rim = radius * (1.0 + (look.fuzz[None, :] * np.cos(k[None, :] * theta[:, None] + look.phases[None, :])).sum(axis=1))
    rho = b / rim
    alpha = np.clip((1.12 - rho) / 0.3, 0.0, 1.0)
    inside = np.clip(1.0 - (b / radius) ** 2, 0.0, 1.0)
    front = np.sqrt(inside) * radius
    normal = (offset - front[:, None] * rays) / radius  # on the sphere; the silhouette normal outside it
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-6)
    wrap = 0.7 + 0.3 * np.maximum(normal @ light["direction"], 0.0)
    fibres = 1.0 + 0.12 * np.sin(23.0 * theta + look.fibre_phase[0]) * np.sin(9.0 * rho + look.fibre_phase[1])
    grey = look.albedo * (light["ambient"] + light["key"] * wrap) * fibres
    return alpha, grey.astype(np.float32), (t_c - front).astype(np.float32)


def _union(boxes, width, height, pad=3):
    boxes = [b for b in boxes if np.all(np.isfinite(b))]
    if not boxes:
        return None
    box = np.array(boxes)
    u0 = int(max(np.floor(box[:, 0].min()) - pad, 0))
    v0 = int(max(np.floor(box[:, 1].min()) - pad, 0))
    u1 = int(min(np.ceil(box[:, 2].max()) + pad + 1, width))
    v1 = int(min(np.ceil(box[:, 3].max()) + pad + 1, height))
    return None if u0 >= u1 or v0 >= v1 else (v0, v1, u0, u1)


def render_dynamic(image, model, rays, solids, pose_at, centres, radii, looks, light, limb_samples: int) -> None:
    """Draw limbs and pom-poms, motion-blurred over the exposure, into ``image`` in place.

    Parameters
    ----------
    image : ndarray of shape (H, W), float32
        The static scene; the moving subject is drawn over it.
    model : PinholeCamera
    rays : ndarray of shape (H, W, 3), float32
        Unit rays through every pixel centre.
    solids : sequence of Solid
    pose_at : callable
        ``pose_at(j)`` → ``{body: (R, p)}`` at the limbs' sample ``j``
        (``0 … limb_samples − 1``, evenly across the exposure).
    centres : ndarray of shape (S, n, 3)
        Pom-pom centres at the ``S`` exposure samples, cm.
    radii : ndarray of shape (n,)
        cm.
    looks : sequence of PomPom
    light : dict
        ``direction`` (3,) unit vector toward the key light, ``key`` and
        ``ambient`` grey levels on white.
    limb_samples : int
        Samples of the exposure at which the limbs are cast (≤ S; the
        pom-poms use all S).
    """
    height, width = image.shape
    samples = centres.shape[0]
    limb_at = np.minimum((np.arange(samples) * limb_samples) // samples, limb_samples - 1)
    poses = [pose_at(j) for j in range(limb_samples)]
    boxes = [solid_bounds(s, *poses[j][s.body], model) for s in solids for j in range(limb_samples)]
    uv = model.project(centres)
    reach = model.principal_distance_px * radii * 1.4 / np.maximum(model.depth(centres), 1.0) + 2
    pom_boxes = [np.array([uv[:, i, 0].min() - reach[:, i].max(), uv[:, i, 1].min() - reach[:, i].max(),
                           uv[:, i, 0].max() + reach[:, i].max(), uv[:, i, 1].max() + reach[:, i].max()]) for i in range(len(radii))]
    window = _union(boxes + pom_boxes, width, height)
    if window is None:
        return
    v0, v1, u0, u1 = window
    base = image[v0:v1, u0:u1].copy()
    win_rays = rays[v0:v1, u0:u1]
    origin = model.centre.astype(np.float32)
    axes = model.rotation[:2].astype(np.float32)
    total = np.zeros_like(base)
    n_solids = len(solids)
    limb = None
    for k in range(samples):
        j = limb_at[k]
        if limb is None or j != limb[0]:
            value, depth = base.copy(), np.full(base.shape, np.inf, dtype=np.float32)
            solid_boxes = [_box_in(boxes[i * limb_samples + j], window) for i in range(n_solids)]
            _shade_solids(solids, solid_boxes, poses[j], origin, win_rays, light, value, depth)
            limb = (j, value, depth)
        value, depth = limb[1].copy(), limb[2].copy()
        for i in range(len(radii)):
            reach_px = float(reach[k, i])
            box = _box_in(np.array([uv[k, i, 0] - reach_px, uv[k, i, 1] - reach_px, uv[k, i, 0] + reach_px, uv[k, i, 1] + reach_px]), window)
            if box is None:
                continue
            alpha, grey, t = _pom_pom(centres[k, i].astype(np.float32), np.float32(radii[i]), looks[i], origin, win_rays[box].reshape(-1, 3), axes, light)
            shape = value[box].shape
            alpha, grey, t = alpha.reshape(shape), grey.reshape(shape), t.reshape(shape)
            under_v, under_d = value[box], depth[box]
            show = (alpha > 0) & (t < under_d)
            under_v[show] = (1 - alpha[show]) * under_v[show] + alpha[show] * grey[show]
            under_d[show & (alpha > 0.5)] = t[show & (alpha > 0.5)]
        total += value
    image[v0:v1, u0:u1] = total / samples


def target_visibility(solids, poses, model, centres, radii) -> np.ndarray:
    """Whether every part of each pom-pom is in plain view of a camera (no solid in between).

    Parameters
    ----------
    solids : sequence of Solid
    poses : dict
        ``{body: (R, p)}`` at the instant.
    model : PinholeCamera
    centres : ndarray of shape (n, 3)
        cm.
    radii : ndarray of shape (n,)
        cm.

    Returns
    -------
    ndarray of shape (n,), bool
        False when the segment from the camera centre to the pom-pom's
        centre or to any of 8 points of its outline (at 97 % of the radius,
        in the plane across the line of sight) meets a solid.
    """
    origin = model.centre
    angles = 2 * np.pi * np.arange(_RIM_POINTS) / _RIM_POINTS
    probes = [centres]
    for angle in angles:
        direction = np.cos(angle) * model.rotation[0] + np.sin(angle) * model.rotation[1]
        probes.append(centres + _RIM_FRACTION * radii[:, None] * direction[None, :])
    blocked = segment_blocked(solids, poses, origin, np.concatenate(probes)).reshape(len(probes), len(centres))
    return ~blocked.any(axis=0)
