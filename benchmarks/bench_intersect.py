"""Throughput of :func:`solver.intersect` against a bare batched ``numpy.linalg.solve``.

Run from the repository root (one BLAS/OpenMP thread, so "one core")::

    python -m benchmarks.bench_intersect [--points 1000000] [--repeats 5]

For each camera count (2 and 4) it intersects ``--points`` noisy point-times
(0.5 px) and, in the same run, times ``numpy.linalg.solve`` on the *same* 3 x 3
normal equations of eq. (5), already built (so the bare solve is only the
solve), the closed-form adjugate solve that ``intersect`` uses alone, and
``intersect(..., weighting="reprojection")`` (two solves), and with 4
cameras ``intersect(..., noise_px=0.5)``: the outlier-ray test
(:mod:`solver.rays`) on every point, 1 % of them with one ray 5-50 px off
(columns ``outlier s``, its points per second and its time as a ratio to
the plain ``intersect`` of the same run; ``caught`` is the fraction of the
wrong rays dropped, ``false`` the fraction of clean points with a ray
dropped). The best of ``--repeats`` runs is reported. ``OPENBLAS_CORETYPE`` is left as found and
printed.
"""

import os

for _variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from solver import DLTCamera, intersect, project  # noqa: E402
from solver.normal_equations import feature_weights, ray_features, solve_symmetric  # noqa: E402


def rig(n_cameras: int, rng: np.random.Generator) -> list[DLTCamera]:
    """Cameras 300-400 cm from the origin, spread over 180 deg of azimuth, f = 1000 px."""
    cameras = []
    for index in range(n_cameras):
        azimuth = np.pi * index / n_cameras + rng.uniform(-0.2, 0.2)
        centre = rng.uniform(300, 400) * np.array([np.cos(azimuth), np.sin(azimuth), 0.3])
        forward = -centre / np.linalg.norm(centre)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])
        k = np.array([[1000.0, 0.5, 512.0], [0.0, 1010.0, 400.0], [0.0, 0.0, 1.0]])
        cameras.append(DLTCamera.from_pinhole(k, rotation, -rotation @ centre))
    return cameras


def best_time(function, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls, seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def normal_equations(cameras, image_points):
    """The stacked 3 x 3 systems of eq. (5): N (P, 3, 3), r (P, 3), via einsum."""
    coefficients = np.stack([camera.coefficients for camera in cameras])
    u = image_points[..., :1]
    v = image_points[..., 1:]
    den = coefficients[:, None, 4:7]
    rows_u = coefficients[:, None, 0:3] - den * u
    rows_v = coefficients[:, None, 7:10] - den * v
    rhs_u = u[..., 0] - coefficients[:, None, 3]
    rhs_v = v[..., 0] - coefficients[:, None, 10]
    normal = np.einsum("cni,cnj->nij", rows_u, rows_u) + np.einsum("cni,cnj->nij", rows_v, rows_v)
    rhs = np.einsum("cni,cn->ni", rows_u, rhs_u) + np.einsum("cni,cn->ni", rows_v, rhs_v)
    return normal, rhs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    rng = np.random.default_rng(2026)
    print(f"numpy {np.__version__}, {platform.processor() or platform.machine()}, "
          f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}, "
          f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    header = (f"{'cameras':>7} {'points':>9} {'intersect s':>12} {'points/s':>10} "
              f"{'bare solve s':>13} {'ratio':>6} {'adjugate s':>11} {'reweighted s':>13} "
              f"{'max err cm':>10} {'outlier s':>10} {'points/s':>9} {'ratio':>6} {'caught':>7} "
              f"{'false':>7}")
    print(header)
    for n_cameras in (2, 4):
        cameras = rig(n_cameras, rng)
        truth = rng.uniform(-30, 30, size=(args.points, 3))
        observed = np.stack([project(camera, truth) for camera in cameras])
        observed += rng.normal(0.0, 0.5, size=observed.shape)

        result = intersect(cameras, observed)
        t_intersect = best_time(lambda: intersect(cameras, observed), args.repeats)

        normal, rhs = normal_equations(cameras, observed)
        t_solve = best_time(lambda: np.linalg.solve(normal, rhs[..., None]), args.repeats)
        bare = np.linalg.solve(normal, rhs[..., None])[..., 0]

        stacked = feature_weights(np.stack([c.coefficients for c in cameras])) @ ray_features(
            observed, np.ones(observed.shape[:2]))
        t_adjugate = best_time(lambda: solve_symmetric(stacked), args.repeats)
        t_reweighted = best_time(lambda: intersect(cameras, observed, weighting="reprojection"),
                                 args.repeats)

        agreement = np.abs(result.points - bare).max()
        if agreement > 1e-6:
            raise SystemExit(f"intersect and the bare solve disagree by {agreement:.2e} cm")
        error = np.abs(result.points - truth).max()
        print(f"{n_cameras:>7} {args.points:>9} {t_intersect:>12.3f} "
              f"{args.points / t_intersect:>10.3g} {t_solve:>13.3f} "
              f"{t_intersect / t_solve:>6.2f} {t_adjugate:>11.3f} {t_reweighted:>13.3f} "
              f"{error:>10.3f} {outlier_columns(cameras, observed, rng, args.repeats, t_intersect)}")


def outlier_columns(cameras, observed, rng, repeats, t_plain) -> str:
    """Time and outcome of the outlier test with 1 % of one camera's rays 5-50 px off."""
    if len(cameras) < 3:
        return ""
    wrong = rng.random(observed.shape[1]) < 0.01
    offset = rng.normal(size=(int(wrong.sum()), 2))
    offset *= rng.uniform(5, 50, size=(offset.shape[0], 1)) / np.linalg.norm(offset, axis=1,
                                                                              keepdims=True)
    spoiled = observed.copy()
    spoiled[1, wrong] += offset
    t_test = best_time(lambda: intersect(cameras, spoiled, noise_px=0.5), repeats)
    dropped = intersect(cameras, spoiled, noise_px=0.5).dropped
    points = observed.shape[1]
    return (f"{t_test:>10.3f} {points / t_test:>9.3g} {t_test / t_plain:>6.2f} "
            f"{dropped[1, wrong].mean():>7.3f} {dropped[:, ~wrong].any(axis=0).mean():>7.1e}")


if __name__ == "__main__":
    main()
