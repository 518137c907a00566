"""Open and validate a sequence folder (docs/contracts.md, "Sequence folder").

Layout::

    calibration.toml              Pose2Sim/OpenCV calibration, one table per camera
    videos/<camera>.mp4           (.avi/.mov/.mkv also accepted), or
    images/<camera>/<frame>.png   (.jpg also accepted; sorted naturally by number)
    background/<camera>.png       optional empty-scene plates
    groundtruth.csv               optional, see :mod:`mvpose.sequence.pose_table`
    sequence.toml                 optional, see :mod:`mvpose.sequence.sequence_toml`

Calibration camera names are matched to media names exactly, else after
normalisation (``cam_01`` == ``cam01``), never by guessing
(:mod:`mvpose.sequence.camera_names`).  Frames are streamed: the
:class:`Sequence` holds one open frame source per camera and decodes one
synchronised frame set at a time.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import cv2
import numpy as np

from mvpose.errors import SequenceError
from mvpose.sequence.camera_checks import SequenceWarning, check_decoded_size, check_intrinsics, check_rig
from mvpose.sequence.camera_names import match_camera_names
from mvpose.sequence.frame_source import (
    IMAGE_EXTENSIONS,
    VIDEO_EXTENSIONS,
    ImageFolderFrameSource,
    VideoFrameSource,
)
from mvpose.sequence.sequence_toml import SequenceInfo, read_sequence_toml

if TYPE_CHECKING:
    from mvpose.cameras.pinhole import PinholeCamera

FrameSource = VideoFrameSource | ImageFolderFrameSource


def _warn(message: str) -> None:
    warnings.warn(message, SequenceWarning, stacklevel=3)


def _find_media(root: Path) -> dict[str, Path]:
    """Media name -> video file or image folder, from ``videos/`` and ``images/``."""
    media: dict[str, Path] = {}
    videos = root / "videos"
    if videos.is_dir():
        for p in sorted(videos.iterdir()):
            if p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS and not p.name.startswith("."):
                if p.stem in media:
                    raise SequenceError(
                        f"{videos}: camera '{p.stem}' has several videos ({media[p.stem].name}, "
                        f"{p.name}); keep one video per camera"
                    )
                media[p.stem] = p
    images = root / "images"
    if images.is_dir():
        for p in sorted(images.iterdir()):
            if p.is_dir() and not p.name.startswith("."):
                if p.name in media:
                    raise SequenceError(
                        f"{root}: camera '{p.name}' has both a video ({media[p.name]}) and an "
                        f"image folder ({p}); keep one of them"
                    )
                media[p.name] = p
    return media


def _frame_range(frames: object, n_frames: int, root: Path) -> range:
    if frames is None:
        return range(n_frames)
    if isinstance(frames, slice):
        frames = range(*frames.indices(n_frames))  # Python slice semantics: clamped
    elif isinstance(frames, tuple) and len(frames) == 2:
        start, stop = frames
        frames = range(int(start), n_frames if stop is None else int(stop))
    if not isinstance(frames, range) or frames.step <= 0:
        raise SequenceError(
            f"{root}: frames must be None, (start, stop), a slice or a range with a positive step, got {frames!r}"
        )
    if frames.start < 0 or frames.stop > n_frames or frames.start >= frames.stop:
        raise SequenceError(
            f"{root}: frame range [{frames.start}, {frames.stop}) is outside [0, {n_frames}): "
            f"the sequence has {n_frames} frames; choose a non-empty range inside it"
        )
    return frames


def _within_common_frames(frames: object, n_common: int) -> bool:
    """Whether ``frames`` names an end (the stop of a tuple, range or slice) that every camera reaches."""
    stop = None
    if isinstance(frames, tuple) and len(frames) == 2:
        stop = frames[1]
    elif isinstance(frames, (range, slice)):
        stop = frames.stop
    return stop is not None and 0 < int(stop) <= n_common


class BackgroundPlates(Mapping):
    """Camera name -> empty-scene plate (BGR ``uint8``) or ``None``, loaded on first access."""

    def __init__(self, files: dict[str, Path | None], sizes: dict[str, tuple[int, int]]):
        self._files = files
        self._sizes = sizes
        self._cache: dict[str, np.ndarray | None] = {}

    def __getitem__(self, camera: str) -> np.ndarray | None:
        if camera not in self._files:
            raise KeyError(camera)
        if camera not in self._cache:
            file = self._files[camera]
            image = None
            if file is not None:
                image = cv2.imread(str(file), cv2.IMREAD_COLOR)
                if image is None:
                    raise SequenceError(
                        f"{file}: cannot read the background plate of camera {camera}; replace "
                        f"it with a readable .png or remove it"
                    )
                w, h = self._sizes[camera]
                if image.shape[:2] != (h, w):
                    raise SequenceError(
                        f"{file}: background plate of camera {camera} is "
                        f"{image.shape[1]}x{image.shape[0]} but the camera's frames are {w}x{h}; "
                        f"resize the plate to the frame size"
                    )
            self._cache[camera] = image
        return self._cache[camera]

    def __iter__(self) -> Iterator[str]:
        return iter(self._files)

    def __len__(self) -> int:
        return len(self._files)

    def path(self, camera: str) -> Path | None:
        """File of the plate of ``camera`` (``None`` when it has none)."""
        return self._files[camera]


class Sequence:
    """An opened sequence folder; use :func:`open_sequence` to make one.

    ``cameras`` are the calibration's cameras with ``size`` set to the decoded
    frame size, in calibration order; ``camera_names`` their names;
    ``media_names`` the matching video/image-folder names; ``n_frames`` the
    frames per camera; ``frames`` the selected frame range (absolute,
    0-based indices); ``frame_rate`` in frames per second; ``info`` the
    ``sequence.toml`` contents; ``background_plates`` a lazy mapping camera
    name -> plate or ``None``; ``groundtruth_path`` or ``None``.
    """

    def __init__(
        self,
        path: Path,
        cameras: list[PinholeCamera],
        media_names: list[str],
        sources: list[FrameSource],
        n_frames: int,
        frames: range,
        frame_rate: float,
        info: SequenceInfo,
        background_plates: BackgroundPlates,
        groundtruth_path: Path | None,
    ):
        self.path = path
        self.cameras = list(cameras)
        self.camera_names = [c.name for c in cameras]
        self.media_names = list(media_names)
        self.sources = tuple(sources)
        self.n_frames = n_frames
        self.frames = frames
        self.frame_rate = frame_rate
        self.info = info
        self.background_plates = background_plates
        self.groundtruth_path = groundtruth_path

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def frame_time(self, index: int) -> float:
        """Time of frame ``index`` in seconds (frame 0 at t = 0)."""
        return index / self.frame_rate

    def _check(self, index: object) -> int:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise SequenceError(f"{self.path}: frame index must be an integer, got {index!r}")
        if not 0 <= index < self.n_frames:
            raise SequenceError(
                f"{self.path}: frame {index} is outside [0, {self.n_frames}): the sequence has {self.n_frames} frames"
            )
        return int(index)

    def read_frame(self, index: int) -> list[np.ndarray]:
        """The images of frame ``index``, one BGR ``uint8`` ``(H, W, 3)`` per camera."""
        index = self._check(index)
        return [source.read(index) for source in self.sources]

    def read_camera(self, camera: int, index: int) -> np.ndarray:
        """Camera ``camera``'s (0-based, in ``camera_names`` order) BGR ``uint8`` image of frame ``index``.

        Each camera has its own frame source, so different cameras may be read on different threads (one
        thread per camera at a time).
        """
        index = self._check(index)
        if isinstance(camera, bool) or not isinstance(camera, (int, np.integer)) or not 0 <= camera < len(self.sources):
            raise SequenceError(f"{self.path}: camera index must be 0 … {len(self.sources) - 1}, got {camera!r}")
        return self.sources[int(camera)].read(index)

    def iter_frames(self, start: int | None = None, stop: int | None = None) -> Iterator[tuple[int, list[np.ndarray]]]:
        """Yield ``(frame_index, [image per camera])`` in order, one frame set at a time.

        Without arguments iterates the selected ``frames``; ``start``/``stop``
        (absolute indices, ``stop`` exclusive) override it and must lie in
        ``[0, n_frames]``.
        """
        if start is None and stop is None:
            indices = self.frames
        else:
            start = self.frames.start if start is None else start
            stop = self.n_frames if stop is None else stop
            if not (0 <= start < self.n_frames and start < stop <= self.n_frames):
                raise SequenceError(
                    f"{self.path}: frame range [{start}, {stop}) is outside [0, {self.n_frames}): "
                    f"the sequence has {self.n_frames} frames"
                )
            indices = range(start, stop)
        for index in indices:
            yield index, [source.read(index) for source in self.sources]

    def __iter__(self) -> Iterator[tuple[int, list[np.ndarray]]]:
        return self.iter_frames()

    def __len__(self) -> int:
        return len(self.frames)

    def close(self) -> None:
        """Close every frame source (idempotent)."""
        for source in self.sources:
            source.close()

    def __enter__(self) -> Sequence:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"Sequence({str(self.path)!r}, cameras={self.camera_names}, n_frames={self.n_frames}, "
            f"frame_rate={self.frame_rate})"
        )


def check_sequence_files(seq: Sequence) -> dict:
    """Read every file of ``seq`` that a run reads later, so that a broken one fails now rather than mid-run.

    Every background plate (readable, at its camera's frame size) and ``groundtruth.csv`` (a valid pose table;
    rows for frames outside the sequence are warned).  Raises :class:`SequenceError` naming the file and the fix;
    returns ``{"plates": number of plates, "groundtruth_rows": rows or None, "groundtruth_frames": frames}``.
    """
    from mvpose.sequence.pose_table import read_pose_table

    plates = [name for name in seq.camera_names if seq.background_plates.path(name) is not None]
    for name in plates:
        seq.background_plates[name]  # loading it checks it
    out = {"plates": len(plates), "groundtruth_rows": None, "groundtruth_frames": 0}
    if seq.groundtruth_path is not None:
        gt = read_pose_table(seq.groundtruth_path)
        frames = np.unique(gt.frame)
        outside = frames[(frames < 0) | (frames >= seq.n_frames)]
        if len(outside):
            _warn(
                f"{seq.groundtruth_path}: {len(outside)} frame(s) ({', '.join(str(int(f)) for f in outside[:5])}"
                f"{', ...' if len(outside) > 5 else ''}) lie outside the sequence's {seq.n_frames} frames; they are "
                "never scored"
            )
        out.update(groundtruth_rows=len(gt), groundtruth_frames=len(frames))
    return out


#: Bytes hashed at the start of each media file by :func:`sequence_identity`.
IDENTITY_HEAD_BYTES = 1 << 20


def _file_head_sha256(path: Path) -> str:
    with path.open("rb") as fh:
        return hashlib.sha256(fh.read(IDENTITY_HEAD_BYTES)).hexdigest()


def sequence_identity(seq: Sequence) -> dict:
    """What tells one sequence from another, wherever its folder lies (JSON-able; compare with ``==``).

    The calibration file's SHA-256, the cameras and their decoded sizes, the frame count and rate, and per
    camera its media: a video's size and the SHA-256 of its first MiB, or an image folder's file names and
    sizes and the SHA-256 of its first MiB of the first image.  Cheap (no frame is decoded); a results folder
    records it so that ``--resume`` refuses to continue a run on another sequence.
    """
    calibration = seq.path / "calibration.toml"
    media = []
    for name, source in zip(seq.camera_names, seq.sources, strict=True):
        path = Path(source.path)
        if path.is_dir():
            files = list(getattr(source, "files", []))
            listing = hashlib.sha256("\n".join(f"{p.name}:{p.stat().st_size}" for p in files).encode()).hexdigest()
            head = _file_head_sha256(files[0]) if files else ""
            media.append({"camera": name, "images": len(files), "listing_sha256": listing, "head_sha256": head})
        else:
            media.append({"camera": name, "video_bytes": path.stat().st_size, "head_sha256": _file_head_sha256(path)})
    return {
        "calibration_sha256": hashlib.sha256(calibration.read_bytes()).hexdigest() if calibration.is_file() else "",
        "cameras": [f"{c.name} {int(c.size[0])}x{int(c.size[1])}" for c in seq.cameras],
        "n_frames": int(seq.n_frames),
        "frame_rate": float(seq.frame_rate),
        "media": media,
    }


def _match_media(root: Path, calib_names: list[str], media: dict[str, Path]) -> dict[str, str]:
    if not media:
        raise SequenceError(
            f"{root}: no camera media found; put one video per camera in videos/<camera>.mp4 "
            f"(or .avi/.mov/.mkv), or the frames in images/<camera>/<frame>.png"
        )
    match = match_camera_names(calib_names, list(media))
    if match.missing or match.ambiguous:
        problems = []
        if match.missing:
            problems.append(f"no video or image folder for camera(s) {', '.join(match.missing)}")
        if match.ambiguous:
            problems.append(f"camera(s) {', '.join(match.ambiguous)} match several media names")
        raise SequenceError(
            f"{root}: {'; '.join(problems)}. Calibration cameras: {', '.join(calib_names)}; "
            f"media found: {', '.join(sorted(media))}. Names are matched exactly or after "
            f"lower-casing and dropping non-alphanumerics (cam_01 == cam01), never by position: "
            f"rename the files (videos/<camera>.mp4, images/<camera>/) or the `name` keys in "
            f"{root / 'calibration.toml'}"
        )
    for name in match.extra:
        _warn(
            f"{root}: media '{media[name].relative_to(root)}' has no camera in calibration.toml; "
            f"it is ignored (add the camera to the calibration or remove the file)"
        )
    return match.pairs


def _background_files(root: Path, calib_names: list[str]) -> dict[str, Path | None]:
    folder = root / "background"
    files: dict[str, Path] = {}
    if folder.is_dir():
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith("."):
                if p.stem in files:
                    raise SequenceError(
                        f"{folder}: camera '{p.stem}' has several background plates "
                        f"({files[p.stem].name}, {p.name}); keep one"
                    )
                files[p.stem] = p
    match = match_camera_names(calib_names, list(files))
    for name in match.extra:
        _warn(
            f"{files[name]}: background plate matches no camera in calibration.toml; it is "
            f"ignored (rename it to background/<camera>.png)"
        )
    return {c: (files[match.pairs[c]] if c in match.pairs else None) for c in calib_names}


def _adopt_decoded_size(camera: PinholeCamera, source: FrameSource) -> PinholeCamera:
    """``camera`` at the size its frames decode to, after :func:`check_decoded_size` (which refuses a calibration
    for another video size)."""
    w, h = source.size
    if (w, h) == tuple(int(v) for v in camera.size):
        return camera
    check_decoded_size(camera, (w, h), source.path)
    return camera.with_image_size(w, h)


def _resolve_frame_rate(
    root: Path,
    info: SequenceInfo,
    sources: list[FrameSource],
    names: list[str],
    argument: float | None,
) -> float:
    if argument is not None and (isinstance(argument, bool) or not np.isfinite(argument) or argument <= 0):
        raise SequenceError(f"frame_rate must be a positive number of frames per second, got {argument!r}")
    fps = {n: s.fps for n, s in zip(names, sources, strict=True) if s.fps is not None}
    if info.frame_rate is not None:
        rate, origin = info.frame_rate, f"{root / 'sequence.toml'}"
    elif fps:
        values = list(fps.values())
        if max(values) - min(values) > 1e-3 * max(values):
            listing = ", ".join(f"{n}: {v:g}" for n, v in fps.items())
            raise SequenceError(
                f"{root}: the videos report different frame rates ({listing}); set the true rate "
                f"as frame_rate in {root / 'sequence.toml'}"
            )
        rate, origin = float(values[0]), "the video container"
    elif argument is not None:
        return float(argument)
    else:
        raise SequenceError(
            f"{root}: the frame rate is unknown (image folders carry none); add a line frame_rate = <fps> "
            f"to {root / 'sequence.toml'} (create the file if it is missing)"
        )
    if argument is not None and abs(argument - rate) > 1e-9 * rate:
        _warn(f"frame_rate={argument!r} is ignored: {origin} gives {rate:g} frames per second")
    return rate


def open_sequence(
    path: str | Path,
    frame_rate: float | None = None,
    frames: range | tuple[int, int | None] | slice | None = None,
    *,
    truncate_to_shortest: bool = False,
    verify: bool = True,
) -> Sequence:
    """Open and validate the sequence folder at ``path``.

    ``frame_rate`` (fps) is used only when neither ``sequence.toml`` nor the
    video containers give one (needed for image folders).  ``frames``
    selects the frames :meth:`Sequence.iter_frames` streams by default.
    When the cameras have different frame counts this raises, unless
    ``truncate_to_shortest`` or ``frames`` ends within the common frames
    (then it warns and keeps the common frames).  The calibration is checked
    against the decoded frames and the scene (:mod:`mvpose.sequence.camera_checks`).
    ``verify`` decodes the last frame of every video so that a truncated
    file fails here rather than mid-run.  Raises :class:`SequenceError` (or
    ``CalibrationError`` for a bad calibration); warns with
    :class:`SequenceWarning`.
    """
    from mvpose.cameras.calibration_toml import read_calibration

    root = Path(path)
    if not root.is_dir():
        raise SequenceError(f"sequence folder {root} does not exist or is not a folder")
    calib_path = root / "calibration.toml"
    if not calib_path.is_file():
        raise SequenceError(
            f"{root}: no calibration.toml; add the cameras' calibration in the Pose2Sim/OpenCV "
            f"TOML layout as {calib_path}"
        )
    cameras = list(read_calibration(calib_path))
    names = [c.name for c in cameras]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise SequenceError(
            f"{calib_path}: camera name(s) {', '.join(duplicates)} appear more than once; give "
            f"each camera a unique `name`"
        )
    toml_path = root / "sequence.toml"
    info = read_sequence_toml(toml_path) if toml_path.is_file() else SequenceInfo()
    media = _find_media(root)
    pairs = _match_media(root, names, media)

    sources: list[FrameSource] = []
    try:
        for name in names:
            p = media[pairs[name]]
            sources.append(ImageFolderFrameSource(p) if p.is_dir() else VideoFrameSource(p))
        if verify:
            for source in sources:
                if isinstance(source, VideoFrameSource):
                    source.verify()
        counts = [s.n_frames for s in sources]
        n_frames = min(counts)
        if max(counts) != n_frames:
            listing = ", ".join(f"{n}: {c}" for n, c in zip(names, counts, strict=True))
            if not (truncate_to_shortest or _within_common_frames(frames, n_frames)):
                raise SequenceError(
                    f"{root}: the cameras have different frame counts ({listing}); cut the media "
                    f"to one length, or choose frames that every camera has (--frames 0:{n_frames})"
                )
            _warn(f"{root}: different frame counts ({listing}); using the first {n_frames} frames")
        cameras = [_adopt_decoded_size(c, s) for c, s in zip(cameras, sources, strict=True)]
        for camera in cameras:
            check_intrinsics(camera, calib_path)
        check_rig(cameras, calib_path, info.up_axis, info.floor_height)
        rate = _resolve_frame_rate(root, info, sources, names, frame_rate)
        selected = _frame_range(frames, n_frames, root)
        plates = BackgroundPlates(
            _background_files(root, names),
            {c.name: (int(c.size[0]), int(c.size[1])) for c in cameras},
        )
    except BaseException:
        for source in sources:
            source.close()
        raise
    for source in sources:
        source.n_frames = n_frames  # after truncation every source serves the common frames
    gt = root / "groundtruth.csv"
    return Sequence(
        path=root,
        cameras=cameras,
        media_names=[pairs[n] for n in names],
        sources=sources,
        n_frames=n_frames,
        frames=selected,
        frame_rate=rate,
        info=info,
        background_plates=plates,
        groundtruth_path=gt if gt.is_file() else None,
    )
