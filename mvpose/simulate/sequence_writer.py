"""Write a simulated sequence in the sequence-folder layout (docs/contracts.md, "Sequence folder").

A sequence is written into ``<name>.partial/`` and renamed to ``<name>/``
only when complete, so an interrupted ``mvpose simulate`` never leaves a
half-written sequence that looks finished, and a rerun skips the finished ones.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np

from mvpose.cameras.calibration_toml import write_calibration
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.config.toml_writer import toml_text
from mvpose.errors import MvposeError

PARTIAL_SUFFIX = ".partial"


def to_bgr8(colour: np.ndarray) -> np.ndarray:
    """float32 linear RGB in [0, 1] (H, W, 3) -> uint8 BGR, with a display gamma of 1/2.2."""
    rgb = np.clip(colour, 0.0, 1.0) ** (1.0 / 2.2)
    return np.ascontiguousarray((rgb[:, :, ::-1] * 255.0 + 0.5).astype(np.uint8))


class SequenceWriter:
    """Streams one sequence's frames to ``videos/<camera>.mp4`` or ``images/<camera>/<frame>.png``."""

    def __init__(self, final_dir: Path, cameras: list[PinholeCamera], frame_rate: float, images: bool = False):
        self.final_dir = Path(final_dir)
        self.dir = self.final_dir.with_name(self.final_dir.name + PARTIAL_SUFFIX)
        if self.dir.exists():
            shutil.rmtree(self.dir)  # an earlier run was interrupted: start this sequence over
        self.dir.mkdir(parents=True)
        self.cameras = cameras
        self.images = images
        self.frame_rate = frame_rate
        self.n_written = 0
        write_calibration(self.dir / "calibration.toml", cameras)
        self._writers: list[cv2.VideoWriter] = []
        if images:
            for cam in cameras:
                (self.dir / "images" / cam.name).mkdir(parents=True)
        else:
            (self.dir / "videos").mkdir()
            fourcc = cv2.VideoWriter_fourcc(*"mp4v")
            for cam in cameras:
                path = self.dir / "videos" / f"{cam.name}.mp4"
                writer = cv2.VideoWriter(str(path), fourcc, float(frame_rate), (cam.width, cam.height))
                if not writer.isOpened():
                    raise MvposeError(
                        f"cannot open a video writer for {path} (OpenCV lacks the mp4v codec?); "
                        "use --images to write PNG frames instead"
                    )
                self._writers.append(writer)

    def write_background(self, plates: list[np.ndarray]) -> None:
        (self.dir / "background").mkdir(exist_ok=True)
        for cam, plate in zip(self.cameras, plates, strict=True):
            cv2.imwrite(str(self.dir / "background" / f"{cam.name}.png"), plate)

    def write_frame(self, frames_bgr: list[np.ndarray]) -> None:
        for i, (cam, img) in enumerate(zip(self.cameras, frames_bgr, strict=True)):
            if self.images:
                cv2.imwrite(str(self.dir / "images" / cam.name / f"{self.n_written:06d}.png"), img)
            else:
                self._writers[i].write(img)
        self.n_written += 1

    def write_truth(self, masks: list[np.ndarray]) -> None:
        """The truth masks of the frame just written: ``truth/<camera>/<frame>.png`` (uint8 labels)."""
        frame = self.n_written - 1
        for cam, mask in zip(self.cameras, masks, strict=True):
            folder = self.dir / "truth" / cam.name
            folder.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(folder / f"{frame:06d}.png"), mask)

    def finish(self, sequence_info: dict, write_extra) -> Path:
        """Close the videos, write ``sequence.toml`` and the extra files, and publish the folder."""
        for w in self._writers:
            w.release()
        self._writers = []
        (self.dir / "sequence.toml").write_text(toml_text(sequence_info))
        write_extra(self.dir)
        if self.final_dir.exists():
            shutil.rmtree(self.final_dir)
        self.dir.rename(self.final_dir)
        return self.final_dir

    def abort(self) -> None:
        for w in self._writers:
            w.release()
        self._writers = []


def contact_sheet(
    frames: list[list[np.ndarray]],
    frame_indices: list[int],
    camera_names: list[str],
    title: str,
    width_per_view: int = 320,
) -> np.ndarray:
    """A grid image (rows: frames, columns: cameras) of BGR views with labels, for a person to look at."""
    rows = []
    for idx, views in zip(frame_indices, frames, strict=True):
        tiles = []
        for name, img in zip(camera_names, views, strict=True):
            scale = width_per_view / img.shape[1]
            tile = cv2.resize(img, (width_per_view, round(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
            label = f"{name}  frame {idx}"
            (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
            cv2.rectangle(tile, (0, 0), (tw + 10, th + 10), (30, 30, 30), -1)
            cv2.putText(tile, label, (5, th + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
        rows.append(np.hstack(tiles))
    sheet = np.vstack(rows)
    band = np.full((28, sheet.shape[1], 3), 255, np.uint8)
    cv2.putText(band, title, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, sheet])
