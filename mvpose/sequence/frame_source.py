"""Per-camera frame sources that stream frames from a video or an image folder.

A frame source hands out one decoded BGR ``uint8`` image ``(H, W, 3)`` at a
time; it never holds a whole video in memory.  Frame indices are 0-based.
Both sources are context managers and are iterable from any start index.

Truncated or corrupt videos: the container's frame count is trusted as the
video's length; a frame inside that range that cannot be decoded raises
:class:`~mvpose.errors.SequenceError` naming the file and the frame index
(we never silently report a shorter count, since that would desynchronise
the cameras of a sequence).  :meth:`VideoFrameSource.verify` reads the last
frame so that such a file fails when the sequence is opened, not mid-run.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from mvpose.errors import SequenceError

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")

# Forward gaps up to this many frames are bridged by decoding (grab) rather
# than by a container seek, which is slower for short hops.
_MAX_GRAB_GAP = 16

_REENCODE_HINT = (
    "re-encode it, e.g. `ffmpeg -i {name} -c:v libx264 -pix_fmt yuv420p fixed.mp4`, "
    "or export the frames as images/<camera>/<frame>.png"
)


def natural_sort_key(name: str) -> tuple:
    """Sort key that orders embedded numbers by value ("f2" < "f10")."""
    parts = re.split(r"(\d+)", name)
    return tuple((0, int(p)) if p.isdigit() else (1, p.lower()) for p in parts if p != "")


class _FrameSourceBase(ABC):
    """Common iteration/context-manager behaviour of the frame sources."""

    path: Path
    n_frames: int
    width: int
    height: int
    fps: float | None

    @abstractmethod
    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as BGR uint8 (H, W, 3)."""

    @abstractmethod
    def close(self) -> None:
        """Release the underlying file."""

    @property
    def size(self) -> tuple[int, int]:
        """Decoded image size ``(width, height)`` in pixels."""
        return (self.width, self.height)

    def __len__(self) -> int:
        return self.n_frames

    def _check_index(self, index: int) -> int:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise SequenceError(f"{self.path}: frame index must be an integer, got {index!r}")
        index = int(index)
        if not 0 <= index < self.n_frames:
            raise SequenceError(
                f"{self.path}: frame {index} is outside [0, {self.n_frames}) "
                f"({self.n_frames} frames); pass an index in that range"
            )
        return index

    def iter_frames(self, start: int = 0, stop: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, image)`` for frames ``start <= index < stop`` in order."""
        stop = self.n_frames if stop is None else stop
        if not 0 <= start <= stop <= self.n_frames:
            raise SequenceError(
                f"{self.path}: frame range [{start}, {stop}) is outside [0, {self.n_frames}) ({self.n_frames} frames)"
            )
        for index in range(start, stop):
            yield index, self.read(index)

    def __iter__(self) -> Iterator[np.ndarray]:
        for _, image in self.iter_frames():
            yield image

    def __enter__(self):
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class VideoFrameSource(_FrameSourceBase):
    """Stream the frames of one video file through ``cv2.VideoCapture``.

    Attributes: ``n_frames`` (from the container; counted by decoding only
    when the container does not report it), ``fps`` (from the container, or
    ``None`` when it reports none), ``width``/``height`` (pixels, taken from
    the first decoded frame, which may differ from the container header).
    Random access seeks the container and falls back to reopening the file
    and reading sequentially when the seek does not land on the frame.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise SequenceError(
                f"video file {self.path} does not exist; put the camera's video there or fix the sequence folder"
            )
        self._cap = self._open()
        count = round(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(self._cap.get(cv2.CAP_PROP_FPS))
        self.fps = fps if np.isfinite(fps) and fps > 0 else None
        self._next = 0  # index of the frame the next cap.read() returns
        ok, first = self._cap.read()
        if not ok or first is None:
            self._cap.release()
            raise SequenceError(
                f"{self.path}: cannot decode frame 0; the video looks truncated or corrupt; "
                + _REENCODE_HINT.format(name=self.path.name)
            )
        self._next = 1
        self._first = self._as_bgr(first)
        self.height, self.width = self._first.shape[:2]
        if count <= 0:
            count = self._count_by_decoding()
        self.n_frames = count

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise SequenceError(
                f"cannot open video {self.path}: the file is unreadable, truncated or not a "
                f"video OpenCV can decode; " + _REENCODE_HINT.format(name=self.path.name)
            )
        return cap

    def _count_by_decoding(self) -> int:
        n = self._next
        while self._cap.grab():
            n += 1
        self._reopen()
        return n

    def _reopen(self) -> None:
        self._cap.release()
        self._cap = self._open()
        self._next = 0

    @staticmethod
    def _as_bgr(image: np.ndarray) -> np.ndarray:
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        elif image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
        return np.ascontiguousarray(image, dtype=np.uint8)

    def _decode_error(self, index: int) -> SequenceError:
        return SequenceError(
            f"{self.path}: cannot decode frame {index} of {self.n_frames} (the container reports "
            f"{self.n_frames} frames); the video looks truncated or corrupt; "
            + _REENCODE_HINT.format(name=self.path.name)
        )

    def _seek(self, index: int) -> None:
        """Position the capture so that the next read returns frame ``index``."""
        if index == self._next:
            return
        gap = index - self._next
        if self._next >= 0 and 0 < gap <= _MAX_GRAB_GAP:
            for i in range(self._next, index):
                if not self._cap.grab():
                    raise self._decode_error(i)
            self._next = index
            return
        if self._cap.set(cv2.CAP_PROP_POS_FRAMES, float(index)):
            pos = round(self._cap.get(cv2.CAP_PROP_POS_FRAMES))
            if pos == index:
                self._next = index
                return
        # Fallback: the seek failed and left the position unknown, so reopen
        # and decode sequentially up to the frame.
        self._reopen()
        for i in range(self._next, index):
            if not self._cap.grab():
                raise self._decode_error(i)
        self._next = index

    def read(self, index: int) -> np.ndarray:
        """Decoded frame ``index`` as BGR ``uint8`` ``(H, W, 3)``."""
        index = self._check_index(index)
        if self._cap is None:
            raise SequenceError(f"{self.path}: the video source is closed; open it again")
        if self._first is not None:
            first, self._first = self._first, None  # the cached frame 0 is used once
            if index == 0 and self._next == 1:
                return first
        self._seek(index)
        ok, image = self._cap.read()
        if not ok or image is None:
            self._next = -1  # position unknown: force a reseek
            raise self._decode_error(index)
        self._next = index + 1
        image = self._as_bgr(image)
        if image.shape[:2] != (self.height, self.width):
            raise SequenceError(
                f"{self.path}: frame {index} decodes as {image.shape[1]}x{image.shape[0]} but "
                f"frame 0 as {self.width}x{self.height}; re-encode the video at one size"
            )
        return image

    def verify(self) -> None:
        """Decode the last frame; raise SequenceError when the file is truncated."""
        self.read(self.n_frames - 1)

    def close(self) -> None:
        """Release the capture (idempotent)."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None
            self._first = None

    def __repr__(self) -> str:
        return (
            f"VideoFrameSource({str(self.path)!r}, n_frames={self.n_frames}, "
            f"size={self.width}x{self.height}, fps={self.fps})"
        )


class ImageFolderFrameSource(_FrameSourceBase):
    """Stream the frames of a folder of images (``.png``/``.jpg``).

    Frames are the image files sorted naturally by the numbers in their names
    (``2.png`` before ``10.png``); frame ``i`` is the ``i``-th file.  ``fps`` is
    ``None``: an image folder carries no frame rate.
    """

    def __init__(self, folder: str | Path):
        self.path = Path(folder)
        if not self.path.is_dir():
            raise SequenceError(
                f"image folder {self.path} does not exist; put the camera's frames there as <frame>.png or .jpg"
            )
        files = [p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
        if not files:
            raise SequenceError(
                f"image folder {self.path} holds no .png/.jpg frames; add the frames as "
                f"<frame>.png (numbered 0, 1, 2, ...)"
            )
        self.files = sorted(files, key=lambda p: natural_sort_key(p.name))
        self.n_frames = len(self.files)
        self.fps = None
        self._closed = False
        first = self._load(0)
        self.height, self.width = first.shape[:2]

    def _load(self, index: int) -> np.ndarray:
        file = self.files[index]
        image = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if image is None:
            raise SequenceError(
                f"{file}: cannot read frame {index} of image folder {self.path}; the image is "
                f"unreadable or corrupt; replace or re-export it"
            )
        return np.ascontiguousarray(image, dtype=np.uint8)

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as BGR ``uint8`` ``(H, W, 3)``."""
        index = self._check_index(index)
        if self._closed:
            raise SequenceError(f"{self.path}: the image source is closed; open it again")
        image = self._load(index)
        if image.shape[:2] != (self.height, self.width):
            raise SequenceError(
                f"{self.files[index]}: image is {image.shape[1]}x{image.shape[0]} but frame 0 "
                f"of {self.path} is {self.width}x{self.height}; all frames of a camera must "
                f"have one size"
            )
        return image

    def close(self) -> None:
        """Mark the source closed (files are opened per read)."""
        self._closed = True

    def __repr__(self) -> str:
        return f"ImageFolderFrameSource({str(self.path)!r}, n_frames={self.n_frames}, size={self.width}x{self.height})"


def open_frame_source(path: str | Path) -> VideoFrameSource | ImageFolderFrameSource:
    """Open a video file or an image folder as a frame source."""
    path = Path(path)
    if path.is_dir():
        return ImageFolderFrameSource(path)
    return VideoFrameSource(path)
