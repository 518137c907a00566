"""Renderer benchmarks: silhouettes, exemplars, rim extraction, D_C + gradient.

Run from the repository root::

    .venv/bin/python benchmarks/bench_render.py [--repeat 2000]

Prints, after a warm-up (JIT compilation), the median and the minimum wall
time of many runs of each operation.  Goals: perspective silhouette of the
body into 640x480 <= 0.3 ms; orthographic exemplar at library scale (body
64-128 px tall) <= 30 us; D_C + gradient over 3 cameras <= 0.1 ms (rim
extraction timed separately).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.cameras.orthographic import OrthographicCamera
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.chamfer import average_chamfer, average_chamfer_and_gradient
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import render_silhouette
from mvpose.render.rim_vertices import ContourSampler

POSE_DEG = np.array([88, 95, 20, -10, 15, 30, 40, 0, 60, 20, 30, 10, 45], dtype=np.float64)
ROOT = np.array([0.0, 0.0, 1.25])


def look_at(centre, target) -> np.ndarray:
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(z, x), z])


def cameras_around(n: int = 3, radius: float = 4.0) -> list[PinholeCamera]:
    """n 640x480 cameras (f = 800 px, mild distortion) on a circle ~4 m from the body."""
    cams = []
    K = np.array([[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]])
    dist = np.array([-0.1, 0.02, 0.0, 0.0, 0.0])
    for c in range(n):
        az = 2 * np.pi * c / n + 0.3
        centre = np.array([radius * np.cos(az), radius * np.sin(az), 1.9])
        R = look_at(centre, ROOT)
        cams.append(PinholeCamera(f"cam{c}", (640, 480), K, dist, R, -R @ centre))
    return cams


def timeit(fn, repeat: int) -> tuple[float, float]:
    for _ in range(min(50, repeat)):
        fn()
    ts = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - t0
    return float(np.median(ts)), float(ts.min())


def report(name: str, times: tuple[float, float], goal_s: float | None, extra: str = "") -> None:
    med, best = times
    goal = f"goal <= {goal_s * 1e6:7.1f} us" if goal_s else " " * 20
    ok = "" if goal_s is None else ("  ok" if med <= goal_s else "  MISSED")
    print(f"{name:<54s} median {med * 1e6:8.1f} us  min {best * 1e6:8.1f} us  {goal}{ok} {extra}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000, help="timed runs per operation")
    args = parser.parse_args()
    n = args.repeat

    model = load_body_model()
    fk = forward_kinematics(model, np.radians(POSE_DEG)[None], ROOT[None])
    T = fk.part_transforms[0]
    cams = cameras_around(3)

    print(f"body model {model.name!r}, {model.n_parts} parts; {n} timed runs each")
    for n_u, n_v in ((12, 16), (16, 24)):
        mesh = BodyMesh.from_model(model, n_u, n_v)
        r = render_silhouette(mesh, T, cams[0])
        h_px = r.bbox[3] - r.bbox[1]
        report(
            f"perspective 640x480, mesh {n_u}x{n_v} ({mesh.n_triangles} tri)",
            timeit(lambda mesh=mesh, r=r: render_silhouette(mesh, T, cams[0], out=r), n),
            3e-4,
            f"[body {h_px} px tall, {int((r.mask > 0).sum())} px]",
        )

    fk0 = forward_kinematics(model, np.radians(POSE_DEG)[None], np.zeros((1, 3)))
    base = OrthographicCamera.for_azimuth(0.5, 0.1, 1.0, (96, 128))
    for scale, size in ((80.0, (96, 128)), (120.0, (128, 160))):
        w, h = size
        cc = base.R @ np.zeros(3)
        ocam = OrthographicCamera(base.R, scale, ((w - 1) / 2 - cc[0], h * 0.55), size)
        for n_u, n_v in ((6, 8), (8, 12)):
            mesh = BodyMesh.from_model(model, n_u, n_v)
            r = render_silhouette(mesh, fk0.part_transforms[0], ocam)
            h_px = r.bbox[3] - r.bbox[1]
            report(
                f"orthographic {w}x{h}, mesh {n_u}x{n_v} ({mesh.n_triangles} tri)",
                timeit(
                    lambda mesh=mesh, r=r, ocam=ocam: render_silhouette(mesh, fk0.part_transforms[0], ocam, out=r),
                    n,
                ),
                3e-5,
                f"[body {h_px} px tall]",
            )

    # chamfer: observed silhouettes = renders of a nearby pose, rims of the model pose
    obs_pose = np.radians(POSE_DEG + np.array([2, -3, 5, 0, 4, 6, -5, 3, 8, -4, 6, 0, -7]))
    fk_obs = forward_kinematics(model, obs_pose[None], (ROOT + np.array([0.03, -0.02, 0.0]))[None])
    mesh = BodyMesh.from_model(model, 16, 24)
    masks = [render_silhouette(mesh, fk_obs.part_transforms[0], c).mask for c in cams]
    dts = [distance_transform(silhouette_edges(m)) for m in masks]
    sampler = ContourSampler.from_model(model, 0.01)
    report(
        "edges + distance transform, 640x480 (1 camera)",
        timeit(lambda: distance_transform(silhouette_edges(masks[0])), max(50, n // 10)),
        None,
    )
    for silhouette_only in (True, False):
        rims = [sampler.rim(T, c, silhouette_only=silhouette_only) for c in cams]
        report(
            f"rim extraction, 3 cameras (silhouette_only={silhouette_only})",
            timeit(
                lambda so=silhouette_only: [sampler.rim(T, c, silhouette_only=so) for c in cams],
                max(50, n // 10),
            ),
            None,
            f"[{sum(len(x) for x in rims)} rim vertices of {sampler.points.shape[0]}]",
        )
    rims = [sampler.rim(T, c) for c in cams]
    report(
        "D_C (eq. 10), 3 cameras",
        timeit(lambda: average_chamfer(rims, dts, cams, T), n),
        None,
    )
    report(
        "D_C + gradient (eqs. 10, 12), 3 cameras",
        timeit(lambda: average_chamfer_and_gradient(model, fk, rims, dts, cams), n),
        1e-4,
        f"[{sum(len(x) for x in rims)} rim vertices]",
    )


if __name__ == "__main__":
    main()
