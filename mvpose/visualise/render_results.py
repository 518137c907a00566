"""``mvpose render``: a results folder drawn over its sequence, so a person sees at a glance whether it worked.

Writes into the output folder (the results folder by default):

* ``overlay.mp4`` — every camera view side by side (:mod:`mvpose.visualise.overlay`), with the estimated
  model's silhouette outline and keypoint skeleton, the camera names, and a header with the frame number,
  time and likelihood (or "no estimate"); mp4v at the sequence's frame rate;
* ``overlay_frames/frame_<NNNNNN>.png`` — the same frames as PNG, on request (every frame or every N-th);
* ``trajectories.png`` — the 3D plot of the keypoint trajectories (:mod:`mvpose.visualise.trajectory_plot`).

The poses come from ``poses.csv`` (or another pose table: ``poses_online.csv``, ``poses_single_frame.csv``,
a ``groundtruth.csv``); the skeleton is drawn from the table's keypoints, the silhouette from its π and root
through the body model (the generic body unless another is given).  Frames are streamed from the sequence
one frame set at a time.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.visualise import RenderError, RenderWarning
from mvpose.visualise.overlay import MAX_WIDTH, TEXT_COLOUR, WARNING_COLOUR, OverlayDrawer

DEFAULT_POSES = "poses.csv"
#: Default tile height (px) of each camera view in the overlay.
DEFAULT_HEIGHT = 540
VIDEO_NAME = "overlay.mp4"
FRAMES_FOLDER = "overlay_frames"
TRAJECTORY_NAME = "trajectories.png"
#: Keypoints of the table and of the body model's forward kinematics may differ by this much (m).
BODY_TOLERANCE_M = 0.01
#: Largest frame side the mp4v (MPEG-4 part 2) encoder takes.
MAX_VIDEO_SIDE = 8190


@dataclass(frozen=True)
class RenderReport:
    """What :func:`render_results` wrote.

    ``frames``: the rendered frame range (absolute, 0-based); ``n_estimated``: how many of them have an
    estimate; ``size``: (width, height) of the overlay frames in px; ``video``, ``trajectory_plot``: the
    files written (``None`` when not asked for); ``png_files``: the PNG frames written.
    """

    out_dir: Path
    poses_path: Path
    frames: range
    n_estimated: int
    size: tuple[int, int]
    video: Path | None
    png_files: tuple[Path, ...]
    trajectory_plot: Path | None

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def png_dir(self) -> Path | None:
        return self.png_files[0].parent if self.png_files else None


def _poses_path(results: Path, poses: str | Path) -> Path:
    p = Path(poses)
    candidates = [p] if p.is_absolute() else [results / p, p]
    for c in candidates:
        if c.is_file():
            return c
    found = sorted(q.name for q in results.glob("*.csv"))
    listing = f"pose tables there: {', '.join(found)}" if found else "it holds no .csv file"
    if str(poses) == DEFAULT_POSES:
        raise RenderError(
            f"{results}: no {DEFAULT_POSES}, so this is not a results folder of `mvpose estimate` ({listing}); "
            f"run `mvpose estimate --seq SEQ --library LIB --out {results}` first, or name the pose file "
            f"with --poses"
        )
    raise RenderError(f"pose file {poses} not found in {results} ({listing}); pass one of them to --poses")


def _read_run(results: Path) -> dict:
    path = results / "run.json"
    if not path.is_file():
        return {}
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise RenderError(f"{path}: not a run.json written by `mvpose estimate` ({exc}); remove or repair it") from None
    if not isinstance(run, dict):
        raise RenderError(f"{path}: not a run.json written by `mvpose estimate` (not a JSON object)")
    return run


def _same_cameras(a, b) -> bool:
    if [c.name for c in a] != [c.name for c in b]:
        return False
    return all(
        np.allclose(getattr(x, k), getattr(y, k), rtol=1e-9, atol=1e-9)
        for x, y in zip(a, b, strict=True)
        for k in ("K", "dist", "R", "t")
    )


def _check_estimated_on(run: dict, results: Path, seq) -> None:
    """Refuse a sequence whose cameras differ from those of the sequence ``run.json`` says was estimated."""
    from mvpose.cameras.calibration_toml import read_calibration

    named = run.get("sequence")
    if not isinstance(named, str) or not named:
        return
    other = Path(named)
    if other.resolve() == Path(seq.path).resolve():
        return
    calib = other / "calibration.toml"
    if not calib.is_file():
        warnings.warn(
            f"{results / 'run.json'} says the poses were estimated on {other}, which is gone; drawing them "
            f"over {seq.path} (check that it is the same sequence)",
            RenderWarning,
            stacklevel=3,
        )
        return
    theirs = read_calibration(calib)
    if not _same_cameras(theirs, seq.cameras):
        raise RenderError(
            f"{results} was estimated on {other} (run.json), whose cameras ({', '.join(c.name for c in theirs)}) "
            f"differ from those of {seq.path} ({', '.join(seq.camera_names)}): the poses would be drawn with "
            f"the wrong calibration; pass --seq {other}"
        )


def _frame_range(frames, table_frames: np.ndarray, n_frames: int, seq_path: Path) -> range:
    if frames is None:
        if len(table_frames) == 0:
            return range(n_frames)
        return range(int(table_frames.min()), int(table_frames.max()) + 1)
    if isinstance(frames, range):
        selected = frames
    elif isinstance(frames, slice):
        selected = range(*frames.indices(n_frames))
    elif isinstance(frames, tuple) and len(frames) == 2:
        start, stop = frames
        selected = range(0 if start is None else int(start), n_frames if stop is None else int(stop))
    else:
        raise RenderError(f"frames must be None, (start, stop), a slice or a range, got {frames!r}")
    if selected.step != 1 or selected.start < 0 or selected.stop > n_frames or selected.start >= selected.stop:
        raise RenderError(
            f"frame range {selected.start}:{selected.stop} is outside the sequence {seq_path}, which has "
            f"{n_frames} frames (0:{n_frames}); choose A:B with 0 <= A < B <= {n_frames}"
        )
    return selected


def _estimates(table, model):
    """frame -> row indices with an estimate (sorted by person, rank); keypoints (N, 8, 3) filled in from π."""
    from mvpose.body.kinematics import keypoints as body_keypoints

    kp = table.keypoints.copy()
    pose_ok = np.isfinite(table.pose).all(axis=1) & np.isfinite(table.root).all(axis=1)
    kp_ok = np.isfinite(kp).all(axis=(1, 2))
    fill = pose_ok & ~kp_ok
    if fill.any():
        kp[fill] = body_keypoints(model, table.pose[fill], table.root[fill])
    both = pose_ok & kp_ok
    deviation = 0.0
    if both.any():
        fk = body_keypoints(model, table.pose[both], table.root[both])
        deviation = float(np.linalg.norm(fk - table.keypoints[both], axis=2).max())
    rank = table.rank if table.rank is not None else np.zeros(len(table), dtype=np.int64)
    by_frame: dict[int, list[int]] = {}
    for i in np.flatnonzero(pose_ok | kp_ok):
        by_frame.setdefault(int(table.frame[i]), []).append(int(i))
    for rows in by_frame.values():
        rows.sort(key=lambda i: (int(table.person[i]), int(rank[i])))
    return by_frame, kp, pose_ok, deviation


def _check_projects_into_views(seq, keypoints: np.ndarray, poses_path: Path) -> None:
    """Refuse poses none of whose keypoints lands in any camera image: another calibration or world frame."""
    pts = keypoints[np.isfinite(keypoints).all(axis=(1, 2))].reshape(-1, 3)
    if len(pts) == 0:
        return
    for camera in seq.cameras:
        front = camera.depth(pts) > 0.0
        if front.any() and camera.in_image(camera.project(pts[front])).any():
            return
    raise RenderError(
        f"none of the keypoints in {poses_path} projects into any camera image of {seq.path} "
        f"({', '.join(seq.camera_names)}): the poses do not belong to this sequence's cameras (another "
        f"calibration or world frame); pass the sequence they were estimated on with --seq"
    )


def _header(table, rows: list[int], frame: int, time_s: float) -> list[tuple[str, tuple[int, int, int]]]:
    segments = [(f"frame {frame}", TEXT_COLOUR), (f"{time_s:.2f} s", TEXT_COLOUR)]
    if not rows:
        return [*segments, ("no estimate", WARNING_COLOUR)]
    i = rows[0]
    if table.has_estimates:
        ll = float(table.log_likelihood[i])
        segments.append((f"log-likelihood {ll:.1f}" if np.isfinite(ll) else "log-likelihood n/a", TEXT_COLOUR))
        detail = [str(table.source[i])] if table.source[i] else []
        if table.rank[i] >= 0:
            detail.append(f"rank {int(table.rank[i])}")
        if detail:
            segments.append((", ".join(detail), TEXT_COLOUR))
    else:
        segments.append(("(pose table without likelihoods)", TEXT_COLOUR))
    if len(rows) > 1:
        segments.append((f"{len(rows)} people", TEXT_COLOUR))
    return segments


def _open_writer(path: Path, frame_rate: float, size: tuple[int, int]):
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(frame_rate), size)
    if not writer.isOpened():
        writer.release()
        raise RenderError(
            f"cannot write {path}: OpenCV has no mp4v encoder here or the folder is not writable; write PNG "
            f"frames instead (--png --no-video)"
        )
    return writer


def render_results(
    seq_dir: str | Path,
    results_dir: str | Path,
    *,
    out_dir: str | Path | None = None,
    poses: str | Path = DEFAULT_POSES,
    frames: range | tuple[int | None, int | None] | slice | None = None,
    height: int | None = None,
    video: bool = True,
    png_every: int | None = None,
    trajectory_plot: bool = True,
    body: str | Path | None = None,
    max_width: int = MAX_WIDTH,
    progress: Callable[[int, int], None] | None = None,
) -> RenderReport:
    """Draw the poses of ``results_dir`` over the frames of ``seq_dir``; write the overlay video, PNGs, plot.

    ``poses``: the pose table, a name in ``results_dir`` (``poses.csv``, ``poses_online.csv``,
    ``poses_single_frame.csv``) or a path.  ``frames``: (start, stop) absolute 0-based frames, stop
    exclusive (``None``: the frames the pose table covers).  ``height``: tile height of each camera view
    in px (default :data:`DEFAULT_HEIGHT`, or the tallest image's height when that is smaller).
    ``png_every``: also write every N-th frame as PNG into ``overlay_frames/`` (earlier ``frame_*.png``
    there are removed first).  ``body``: body-model TOML of the estimate (default: the results
    folder's ``body.toml`` when it has one, else the generic body).  ``progress(done, total)`` is called
    after each frame.
    """
    import cv2

    from mvpose.body.body_model import load_body_model
    from mvpose.export.results_folder import results_body
    from mvpose.sequence.pose_table import read_pose_table
    from mvpose.sequence.sequence_folder import open_sequence
    from mvpose.visualise.trajectory_plot import plot_keypoint_trajectories, require_matplotlib

    results = Path(results_dir)
    if not results.is_dir():
        raise RenderError(f"results folder {results} does not exist; run `mvpose estimate --out {results}` first")
    if png_every is not None and (isinstance(png_every, bool) or int(png_every) != png_every or png_every < 1):
        raise RenderError(f"png_every must be a whole number of frames >= 1, got {png_every!r}")
    if not (video or png_every or trajectory_plot):
        raise RenderError("nothing to write: ask for the video, PNG frames or the trajectory plot")
    poses_path = _poses_path(results, poses)
    table = read_pose_table(poses_path)
    run = _read_run(results)
    if trajectory_plot:
        require_matplotlib()
    model = load_body_model(results_body(results, body))
    out = Path(out_dir) if out_dir is not None else results

    seq = open_sequence(seq_dir)
    with seq:
        _check_estimated_on(run, results, seq)
        if len(table) and (table.frame.min() < 0 or table.frame.max() >= seq.n_frames):
            bad = table.frame[(table.frame < 0) | (table.frame >= seq.n_frames)]
            raise RenderError(
                f"{poses_path}: frames {int(bad.min())}..{int(bad.max())} lie outside the sequence {seq.path}, "
                f"which has {seq.n_frames} frames (0..{seq.n_frames - 1}): the poses belong to another sequence; "
                f"pass the sequence they were estimated on with --seq"
            )
        selected = _frame_range(frames, table.frame, seq.n_frames, seq.path)
        by_frame, keypoints, pose_ok, deviation = _estimates(table, model)
        _check_projects_into_views(seq, keypoints, poses_path)
        if deviation > BODY_TOLERANCE_M:
            warnings.warn(
                f"{poses_path}: the keypoints differ by up to {100 * deviation:.1f} cm from those of the body "
                f"model {model.name!r} in the same poses, so the silhouettes may not match the skeletons; pass "
                f"the body model of these poses (the one they were estimated or simulated with) as --body",
                RenderWarning,
                stacklevel=2,
            )
        if height is None:
            height = min(DEFAULT_HEIGHT, max(c.height for c in seq.cameras))
        drawer = OverlayDrawer(seq.cameras, model, height, max_width)
        width, frame_height = drawer.size
        if max(width, frame_height) > MAX_VIDEO_SIDE and video:
            raise RenderError(
                f"the overlay frames would be {width}x{frame_height} px, more than the {MAX_VIDEO_SIDE} px the mp4v "
                f"codec takes; choose a smaller --height"
            )
        out.mkdir(parents=True, exist_ok=True)
        png_dir = out / FRAMES_FOLDER
        if png_every:
            png_dir.mkdir(exist_ok=True)
            for old in png_dir.glob("frame_*.png"):
                old.unlink()
        video_path = out / VIDEO_NAME
        partial = out / f".{VIDEO_NAME[:-4]}.partial.mp4"
        writer = _open_writer(partial, seq.frame_rate, drawer.size) if video else None
        pngs: list[Path] = []
        try:
            for done, (f, images) in enumerate(seq.iter_frames(selected.start, selected.stop), start=1):
                rows = by_frame.get(f, [])
                drawn = [i for i in rows if pose_ok[i]]
                canvas = drawer.draw(
                    images,
                    keypoints[rows] if rows else None,
                    table.pose[drawn] if drawn else None,
                    table.root[drawn] if drawn else None,
                    _header(table, rows, f, seq.frame_time(f)),
                )
                if writer is not None:
                    writer.write(canvas)
                if png_every and (f - selected.start) % png_every == 0:
                    png = png_dir / f"frame_{f:06d}.png"
                    if not cv2.imwrite(str(png), canvas):
                        raise RenderError(f"cannot write {png}; check that the folder is writable")
                    pngs.append(png)
                if progress is not None:
                    progress(done, len(selected))
        except BaseException:
            if writer is not None:
                writer.release()
                partial.unlink(missing_ok=True)
            raise
        if writer is not None:
            writer.release()
            partial.replace(video_path)

    shown = sorted(f for f in by_frame if f in selected)
    plot_path = None
    if trajectory_plot:
        track_frames = np.arange(selected.start, selected.stop)
        track = np.full((len(track_frames), 8, 3), np.nan)
        for f in shown:
            track[f - selected.start] = keypoints[by_frame[f][0]]
        plot_path = plot_keypoint_trajectories(out / TRAJECTORY_NAME, track_frames, track, up_axis=seq.info.up_axis)
    return RenderReport(
        out_dir=out,
        poses_path=poses_path,
        frames=selected,
        n_estimated=len(shown),
        size=drawer.size,
        video=video_path if video else None,
        png_files=tuple(pngs),
        trajectory_plot=plot_path,
    )
