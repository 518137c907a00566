"""Tiny synthetic sequence folders for the sequence tests.

Each frame encodes its frame index in the brightness of the top half
(10 + 20 * i) and its camera index in the bottom half (40 + 80 * c), flat
areas that survive mp4v compression within a few grey levels.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mvpose.cameras.calibration_toml import write_calibration
from mvpose.cameras.pinhole import PinholeCamera

WIDTH, HEIGHT = 64, 48
FPS = 25.0


def encoded_frame(frame: int, camera: int, size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    w, h = size
    image = np.empty((h, w, 3), np.uint8)
    image[: h // 2] = 10 + 20 * frame
    image[h // 2 :] = 40 + 80 * camera
    return image


def decode_frame(image: np.ndarray) -> tuple[int, int]:
    """(frame index, camera index) encoded in ``image``."""
    h = image.shape[0]
    frame = round((float(image[: h // 2].mean()) - 10.0) / 20.0)
    camera = round((float(image[h // 2 :].mean()) - 40.0) / 80.0)
    return frame, camera


def make_camera(name: str, index: int, size: tuple[int, int] = (WIDTH, HEIGHT), cx=None, cy=None):
    w, h = size
    K = [
        [60.0, 0.0, (w - 1) / 2 if cx is None else cx],
        [0.0, 60.0, (h - 1) / 2 if cy is None else cy],
        [0.0, 0.0, 1.0],
    ]
    # On a circle of 3 m at 2 m above the floor, looking at a point 1 m above its centre (a plausible rig).
    a = 2.0 * np.pi * index / 5.0
    centre = np.array([3.0 * np.cos(a), 3.0 * np.sin(a), 2.0])
    forward = np.array([0.0, 0.0, 1.0]) - centre
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.stack([right, np.cross(forward, right), forward])
    rvec = cv2.Rodrigues(R)[0].ravel()
    return PinholeCamera.from_rodrigues(name, size, K, [0.0] * 5, rvec, -R @ centre)


def write_video(path: Path, n_frames: int, camera: int, size=(WIDTH, HEIGHT), fps=FPS) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fourcc = "MJPG" if path.suffix == ".avi" else "mp4v"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size)
    if not writer.isOpened():
        raise RuntimeError(f"cannot write test video {path}")
    for i in range(n_frames):
        writer.write(encoded_frame(i, camera, size))
    writer.release()
    return path


def write_image_folder(folder: Path, n_frames: int, camera: int, size=(WIDTH, HEIGHT)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n_frames):
        cv2.imwrite(str(folder / f"{i}.png"), encoded_frame(i, camera, size))
    return folder


def build_sequence(
    root: Path,
    calib_names=("cam_01", "cam_02", "cam_03"),
    media_names=("cam01", "cam02", "cam03"),
    n_frames=12,
    kind: str = "video",
    media_size=(WIDTH, HEIGHT),
    calib_sizes=None,
    principal_points=None,
    sequence_toml: str | None = None,
    backgrounds=(),
) -> Path:
    """Write a sequence folder; ``n_frames`` an int or one count per medium."""
    root.mkdir(parents=True, exist_ok=True)
    counts = [n_frames] * len(media_names) if isinstance(n_frames, int) else list(n_frames)
    cameras = []
    for c, name in enumerate(calib_names):
        size = media_size if calib_sizes is None else calib_sizes[c]
        cx, cy = (None, None) if principal_points is None else principal_points[c]
        cameras.append(make_camera(name, c, size, cx, cy))
    write_calibration(root / "calibration.toml", cameras)
    for c, name in enumerate(media_names):
        if kind == "video":
            write_video(root / "videos" / f"{name}.mp4", counts[c], c, media_size)
        else:
            write_image_folder(root / "images" / name, counts[c], c, media_size)
    for c, name in backgrounds:
        (root / "background").mkdir(exist_ok=True)
        cv2.imwrite(str(root / "background" / f"{name}.png"), encoded_frame(0, c, media_size))
    if sequence_toml is not None:
        (root / "sequence.toml").write_text(sequence_toml)
    return root
