"""A tiny synthetic rig for the 2D keypoint tests: four cameras with lens distortion around a waving subject,
a sequence folder (calibration, one black PNG per frame) and detections made by projecting the known joints."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mvpose.cameras.calibration_toml import write_calibration
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.keypoints2d.openpose_json import write_openpose_camera
from mvpose.keypoints2d.skeletons import Skeleton
from mvpose.keypoints2d.synthetic import joints_from_keypoints, project_joints_to_detections
from mvpose.sequence.pose_table import ANGLE_COLUMNS, PoseTable, write_pose_table
from mvpose.simulate.camera_rig import look_at_rotation

FPS = 30.0
N_FRAMES = 6
TARGET = np.array([0.1, -0.2, 1.1])
SIZE = (240, 320)  # portrait, like the real trial


def make_cameras() -> list[PinholeCamera]:
    """cam_01 … cam_04 on a circle of 4 m around the subject, 1.4-2.0 m high, each with its own distortion."""
    cams = []
    for i in range(4):
        a = np.radians((20.0, 95.0, 170.0, 255.0)[i])  # no two cameras opposite (their rays would align)
        centre = TARGET + np.array([4.0 * np.cos(a), 4.0 * np.sin(a), 0.3 + 0.2 * i])
        R = look_at_rotation(centre, TARGET)
        w, h = SIZE
        K = np.array([[420.0, 0.0, w / 2 - 3.0 + i], [0.0, 423.0, h / 2 + 2.0], [0.0, 0.0, 1.0]])
        dist = np.array([-0.08 + 0.02 * i, 0.03, 1e-3, -5e-4, 0.0])
        cams.append(PinholeCamera(f"cam_{i + 1:02d}", SIZE, K, dist, R, -R @ centre))
    return cams


def keypoints_b(n: int = N_FRAMES) -> np.ndarray:
    """(n, 8, 3) keypoints B of a subject facing +x at TARGET, raising the right arm frame by frame."""
    t = np.arange(n, dtype=np.float64)
    kp = np.empty((n, 8, 3))
    base = np.asarray(TARGET)
    kp[:, 0] = base
    kp[:, 1] = base + np.array([0.02, 0.0, 0.40])
    kp[:, 2] = base + np.array([0.0, 0.19, 0.20])  # left shoulder
    kp[:, 3] = base + np.array([0.05, 0.22, -0.10])
    kp[:, 4] = base + np.array([0.25, 0.20, -0.20])
    kp[:, 5] = base + np.array([0.0, -0.19, 0.20])  # right shoulder
    angle = np.radians(10.0 + 15.0 * t)
    kp[:, 6] = kp[:, 5] + 0.30 * np.stack([np.zeros(n), -np.sin(angle), -np.cos(angle)], axis=1)
    forearm = np.stack([0.3 * np.ones(n), -np.sin(angle), -np.cos(angle)], axis=1)
    kp[:, 7] = kp[:, 6] + 0.26 * forearm / np.linalg.norm(forearm, axis=1, keepdims=True)
    return kp


def groundtruth_table(kp: np.ndarray) -> PoseTable:
    n = len(kp)
    frame = np.arange(n)
    return PoseTable(frame=frame, time=frame / FPS, person=np.zeros(n, dtype=np.int64),
                     pose=np.full((n, len(ANGLE_COLUMNS)), np.nan), root=kp[:, 0], keypoints=kp)  # fmt: skip


def write_sequence(root: Path, cameras: list[PinholeCamera], kp: np.ndarray) -> Path:
    """calibration.toml, images/<camera>/<frame>.png (black), sequence.toml and groundtruth.csv."""
    root.mkdir(parents=True, exist_ok=True)
    write_calibration(root / "calibration.toml", cameras)
    for cam in cameras:
        folder = root / "images" / cam.name.replace("_", "")
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(len(kp)):
            cv2.imwrite(str(folder / f"{i}.png"), np.zeros((cam.height, cam.width, 3), np.uint8))
    (root / "sequence.toml").write_text(f"frame_rate = {FPS}\n")
    write_pose_table(root / "groundtruth.csv", groundtruth_table(kp))
    return root


def write_detections(
    root: Path, cameras: list[PinholeCamera], kp: np.ndarray, skeleton: Skeleton, *, noise_px: float = 0.0
) -> list[np.ndarray]:
    """OpenPose JSON folders cam01_json … of the joints of ``kp`` projected in ``skeleton``'s layout."""
    dets = project_joints_to_detections(cameras, joints_from_keypoints(kp), skeleton, noise_px=noise_px)
    for cam, det in zip(cameras, dets, strict=True):
        write_openpose_camera(root, cam.name.replace("_", ""), {i: det[i] for i in range(len(kp))})
    return dets
