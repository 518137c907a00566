"""Draw docs/body_model.png: the generic body, its keypoints and the axis of every joint angle.

Run from the repository root: ``.venv/bin/python scripts/draw_body_model.py``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mvpose.body.body_model import ANGLE_NAMES, load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.cameras.orthographic import OrthographicCamera
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette

SIZE = (360, 440)
SCALE = 230.0  # px per metre
POSES = {
    "neutral (90, 90, 0, 0, 0, 0, 15, 0, 0, ...)": np.radians([90, 90, 0, 0, 0, 0, 15, 0, 0, 0, 15, 0, 0]),
    "left arm raised, elbow bent (phi_s=30, theta_s=80, theta_e=70)": np.radians(
        [90, 90, 0, 0, 0, 30, 80, 0, 70, 0, 15, 0, 0]
    ),
}
COLOURS = {"t": (40, 40, 200), "h": (0, 140, 0), "s": (200, 90, 0), "e": (150, 0, 150)}


def _view(model, mesh, pose, azimuth_deg: float, label: str) -> np.ndarray:
    root = np.array([0.0, 0.0, 0.0])
    cam = OrthographicCamera.for_azimuth(np.radians(azimuth_deg), 0.0, SCALE, SIZE)
    fk = forward_kinematics(model, pose, root)
    r = render_silhouette(mesh, fk.part_transforms[0], cam)
    img = np.full((SIZE[1], SIZE[0], 3), 255, np.uint8)
    shade = (180 + 8 * r.labels.astype(np.int16)).clip(0, 255).astype(np.uint8)
    img[r.mask > 0] = np.stack([shade] * 3, axis=-1)[r.mask > 0]
    for name, axis, pivot in zip(ANGLE_NAMES, fk.dof_axes[0], fk.dof_pivots[0], strict=True):
        if name.endswith("_r"):
            continue
        a = cam.project(pivot[None])[0]
        b = cam.project((pivot + 0.12 * axis)[None])[0]
        col = COLOURS[name.split("_")[1][0]]
        cv2.arrowedLine(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), col, 2, tipLength=0.25)
        cv2.putText(img, name, tuple(np.round(b + 3).astype(int)), cv2.FONT_HERSHEY_SIMPLEX, 0.38, col, 1, cv2.LINE_AA)
    for p in cam.project(fk.keypoints[0]):
        cv2.circle(img, tuple(np.round(p).astype(int)), 4, (0, 0, 0), -1)
    origin = cam.project(np.zeros((1, 3)))[0] + [-140, 170]
    for k, col in enumerate(((0, 0, 230), (0, 160, 0), (230, 0, 0))):
        tip = cam.project(np.eye(3)[k][None] * 0.15)[0] - cam.project(np.zeros((1, 3)))[0]
        cv2.arrowedLine(img, tuple(np.round(origin).astype(int)), tuple(np.round(origin + tip).astype(int)), col, 2)
    cv2.putText(img, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> None:
    model = load_body_model()
    mesh = BodyMesh.from_model(model, 16, 24)
    rows = []
    for title, pose in POSES.items():
        front = _view(model, mesh, pose, 0.0, "front (camera on +x)")
        side = _view(model, mesh, pose, 90.0, "left side (camera on +y)")
        band = np.full((24, 2 * SIZE[0], 3), 235, np.uint8)
        cv2.putText(band, title, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        rows += [band, np.hstack([front, side])]
    out = Path(__file__).resolve().parents[1] / "docs" / "body_model.png"
    cv2.imwrite(str(out), np.vstack(rows))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
