"""Fixtures of the visualise tests: a tiny sequence folder (3 cameras, one portrait, with distortion) and a
results folder whose poses.csv is made with the generic body's forward kinematics (no estimate run)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.cameras.calibration_toml import write_calibration
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.sequence.pose_table import PoseTable, write_pose_table
from mvpose.simulate.camera_rig import look_at_rotation

N_FRAMES = 8  # frames in the sequence
POSE_FRAMES = 6  # poses.csv covers frames 0..5
MISSING = 2  # the frame of poses.csv without an estimate
FPS = 10.0
ROOT = np.array([0.1, -0.1, 1.2])
POSE_DEG = np.array([90, 90, 20, 0, 0, 30, 40, 0, 60, 20, 30, 10, 45], dtype=np.float64)
BACKGROUND = 70  # grey level of the tiny frames


def make_cameras() -> list[PinholeCamera]:
    """Two landscape 160x120 cameras and a portrait 96x128 one, about 4 m away, all with lens distortion."""
    specs = [
        ("cam_a", (160, 120), [3.6, 1.0, 1.8], [-0.20, 0.05, 1e-3, -5e-4, 0.0]),
        ("cam_b", (160, 120), [-1.2, 3.8, 2.0], [-0.10, 0.02, 0.0, 0.0, 0.0]),
        ("cam_p", (96, 128), [-2.8, -2.6, 1.6], [0.05, 0.0, 0.0, 0.0, 0.0]),
    ]
    cams = []
    for name, (w, h), centre, dist in specs:
        f = 1.1 * max(w, h)
        K = np.array([[f, 0.0, w / 2 - 1.3], [0.0, f, h / 2 + 0.7], [0.0, 0.0, 1.0]])
        R = look_at_rotation(centre, ROOT)
        cams.append(PinholeCamera(name, (w, h), K, np.array(dist), R, -R @ np.asarray(centre)))
    return cams


def frame_image(size: tuple[int, int], frame: int) -> np.ndarray:
    w, h = size
    return np.full((h, w, 3), BACKGROUND + 3 * frame, dtype=np.uint8)


def poses_table(model, n: int = POSE_FRAMES, missing: int | None = MISSING, first: int = 0) -> PoseTable:
    """A waving right arm at ROOT, one row per frame ``first``.. ``first + n``; row ``missing`` empty."""
    pose = np.tile(np.radians(POSE_DEG), (n, 1))
    pose[:, 9] += np.radians(15.0) * np.arange(n)
    root = np.tile(ROOT, (n, 1))
    kp = keypoints(model, pose, root)
    ll = -40.0 - np.arange(n, dtype=np.float64)
    person, rank = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    source = np.array(["detection"] * n, dtype="<U10")
    if missing is not None:
        pose[missing], root[missing], kp[missing], ll[missing] = np.nan, np.nan, np.nan, np.nan
        person[missing], rank[missing], source[missing] = -1, -1, ""
    frame = np.arange(first, first + n)
    return PoseTable(
        frame=frame, time=frame / FPS, person=person, pose=pose, root=root, keypoints=kp,
        log_likelihood=ll, rank=rank, source=source,
    )  # fmt: skip


def write_sequence(root: Path, cameras, n_frames: int = N_FRAMES) -> Path:
    root.mkdir(parents=True)
    write_calibration(root / "calibration.toml", cameras)
    for cam in cameras:
        path = root / "videos" / f"{cam.name}.mp4"
        path.parent.mkdir(exist_ok=True)
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, cam.size)
        for i in range(n_frames):
            writer.write(frame_image(cam.size, i))
        writer.release()
    return root


def write_results(folder: Path, table: PoseTable, sequence: Path | None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    write_pose_table(folder / "poses.csv", table)
    if sequence is not None:
        (folder / "run.json").write_text(json.dumps({"sequence": str(sequence.resolve()), "config": {}}))
    return folder


@pytest.fixture(scope="session")
def model():
    return load_body_model()


@pytest.fixture(scope="session")
def cameras():
    return make_cameras()


@pytest.fixture(scope="session")
def sequence_dir(tmp_path_factory, cameras) -> Path:
    """The tiny sequence folder: 8 frames per camera, mp4v videos at 10 fps."""
    return write_sequence(tmp_path_factory.mktemp("vis") / "seq", cameras)


@pytest.fixture(scope="session")
def results_dir(tmp_path_factory, sequence_dir, model) -> Path:
    """A results folder (poses.csv + run.json) over frames 0..5 of ``sequence_dir``, frame 2 without estimate.

    Read-only: tests write their outputs elsewhere (``out_dir=``).
    """
    return write_results(tmp_path_factory.mktemp("vis") / "results", poses_table(model), sequence_dir)
