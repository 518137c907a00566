"""``mvpose render --stages``: what each stage of the cascade saw, per camera, to find the stage that went wrong.

For each drawn frame one PNG, ``stages/frame_<NNNNNN>.png``: one row per camera, one column per stage,

1. **foreground** — the §3.3 segmentation mask (magenta; the pixels a plate never saw and the colour cut
   disputed in yellow) over the camera image;
2. **subject mask** — the cleaned subject mask (green: the subject blob's voxels re-projected and
   intersected with the segmentation, the silhouette matching sees) and its region of interest (white box);
3. **carved blobs** — the carved volume re-projected: every occupied voxel (grey), the accepted blobs that
   are not the subject (red), the subject blob (yellow, its voxels below ``h_torso`` darker);
4. **exemplar verification**, **rendering verification**, **local optimisation** — the best 1–3
   hypotheses each stage kept (``hypotheses.h5``, ``stage_<name>/``, best first) as keypoint skeletons
   projected with the camera's distortion: the bones in the rank's colour (1st green, 2nd magenta, 3rd
   white), the joints in the overlay's side colours (the subject's left blue, right orange, centre yellow),
   over the outline of the cleaned mask.

The pre-processing is run again, frame by frame, from the estimate's first frame (or the sequence's start)
up to the last drawn frame, because the background model adapts as it goes; it uses the run's
``[preprocess]`` settings (``hypotheses.h5``'s recorded settings, else ``run.json``), its ``start_xy``, and
the library's scale (``[exemplars] scale_px_per_m``) for the subject masks, or
:data:`DEFAULT_LIBRARY_SCALE` when no library is known.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mvpose.visualise import RenderError, RenderWarning
from mvpose.visualise.overlay import (
    SILHOUETTE_COLOUR,
    TEXT_COLOUR,
    WARNING_COLOUR,
    draw_silhouette,
    draw_skeleton,
    draw_text,
    project_to_tile,
    resize_to_tile,
    skeleton_points,
)

STAGES_FOLDER = "stages"
HYPOTHESES_FILE = "hypotheses.h5"
#: The stages of ``hypotheses.h5`` drawn, in cascade order: (group name after ``stage_``, column label).
HYPOTHESIS_STAGES: tuple[tuple[str, str], ...] = (
    ("exemplar_verification", "exemplar verification"),
    ("rendering_verification", "rendering verification"),
    ("optimisation", "local optimisation"),
    ("arm_search", "arm search"),
)
#: Column labels, left to right.
PANELS: tuple[str, ...] = ("foreground", "subject mask", "carved blobs", *(label for _, label in HYPOTHESIS_STAGES))
#: Default height (px) of each camera's tile.
DEFAULT_STAGE_HEIGHT = 300
#: Library scale (px/m) of the subject masks when no library is given (the library presets' value).
DEFAULT_LIBRARY_SCALE = 60.0
#: Bone colours (BGR) of the 1st, 2nd and 3rd hypothesis of a stage; at most this many are drawn.
RANK_COLOURS: tuple[tuple[int, int, int], ...] = ((80, 230, 80), (230, 80, 230), (235, 235, 235))
MAX_HYPOTHESES = len(RANK_COLOURS)
#: Colours (BGR) of the pre-processing panels.
FOREGROUND_COLOUR = (230, 60, 230)
DISPUTED_COLOUR = (0, 200, 255)
MASK_COLOUR = SILHOUETTE_COLOUR
OCCUPIED_COLOUR = (170, 170, 170)
OTHER_BLOB_COLOUR = (70, 70, 255)
SUBJECT_COLOUR = (0, 230, 255)
SUBJECT_LOW_COLOUR = (0, 130, 190)
ROI_COLOUR = (255, 255, 255)
#: Value of a disputed pixel in a segmentation mask (mvpose.preprocess.background_model).
_DISPUTED = 128


# -- settings ---------------------------------------------------------------------------------------------------


def run_preprocess_config(config: Mapping | None, source: str):
    """The ``[preprocess]`` settings a run recorded, as :class:`~mvpose.estimate.estimate_config.PreprocessConfig`
    (the pictures re-run the pre-processing exactly as ``mvpose estimate`` ran it).  Keys this version does not
    know (a run of another version) are left out and missing ones keep their defaults; a known key with an
    invalid value means a damaged ``run.json``."""
    from mvpose.config.schema import from_table
    from mvpose.errors import ConfigError
    from mvpose.estimate.estimate_config import PreprocessConfig

    if config is None:
        return PreprocessConfig()
    if not isinstance(config, Mapping):
        raise RenderError(f"{source}: the recorded configuration is not a table; rerun `mvpose estimate`")
    table = config.get("preprocess", {})
    if not isinstance(table, Mapping):
        raise RenderError(f"{source}: preprocess is not a table in the recorded configuration")
    known = {k: v for k, v in table.items() if k in PreprocessConfig.__dataclass_fields__}
    try:
        return from_table(PreprocessConfig, known, f"{source}: preprocess")
    except ConfigError as exc:
        raise RenderError(f"{exc}; the run's configuration is damaged, rerun `mvpose estimate`") from None


@dataclass(frozen=True)
class StagesReport:
    """What :func:`render_stages` wrote.

    ``frames``: the frame range asked for (absolute, 0-based); ``processed_from``: the frame the pre-processing
    started at; ``png_files``: the pictures written; ``size``: (width, height) of each picture in px;
    ``library_scale``: px/m of the subject masks, from ``library`` (``None``: the default scale);
    ``n_subject``: drawn frames in which pre-processing found a subject blob; ``n_estimated``: drawn frames
    ``hypotheses.h5`` holds.
    """

    out_dir: Path
    frames: range
    processed_from: int
    png_files: tuple[Path, ...]
    size: tuple[int, int]
    library_scale: float
    library: Path | None
    n_subject: int
    n_estimated: int

    @property
    def png_dir(self) -> Path:
        return self.out_dir / STAGES_FOLDER


# -- drawing ------------------------------------------------------------------------------------------------------


def mask_in_tile(features, scale: float, size: tuple[int, int]) -> np.ndarray:
    """The cleaned mask of ``features`` (a :class:`~mvpose.preprocess.foreground_features.CameraFeatures`,
    at the library scale inside its ROI) resampled into a tile ``scale`` times the full image, of ``size``
    (w, h): uint8, 255 inside.  Each tile pixel centre is mapped to a full-resolution pixel (the pixel-centre
    rule) and then into the features' camera (:meth:`CameraFeatures.from_full`, upright views included);
    the nearest mask pixel is read."""
    w, h = size
    out = np.zeros((h, w), np.uint8)
    x0, y0, x1, y1 = features.roi_full
    tx0 = max(0, math.floor(scale * (x0 + 0.5) - 0.5) - 2)
    ty0 = max(0, math.floor(scale * (y0 + 0.5) - 0.5) - 2)
    tx1 = min(w, math.ceil(scale * (x1 - 0.5) - 0.5) + 3)
    ty1 = min(h, math.ceil(scale * (y1 - 0.5) - 0.5) + 3)
    if tx1 <= tx0 or ty1 <= ty0:
        return out
    jj, ii = np.meshgrid(np.arange(tx0, tx1, dtype=np.float64), np.arange(ty0, ty1, dtype=np.float64))
    full = (np.stack([jj.ravel(), ii.ravel()], axis=1) + 0.5) / scale - 0.5
    p = features.from_full(full) - np.asarray(features.roi[:2], dtype=np.float64)
    map_x = p[:, 0].reshape(jj.shape).astype(np.float32)
    map_y = p[:, 1].reshape(jj.shape).astype(np.float32)
    out[ty0:ty1, tx0:tx1] = cv2.remap(
        np.ascontiguousarray(features.mask), map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
    )
    return out


def _dim(tile: np.ndarray, factor: float) -> np.ndarray:
    return (tile.astype(np.float32) * factor + 0.5).astype(np.uint8)


def _mask_to_tile(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if mask.shape[:2] == (size[1], size[0]):
        return mask
    return cv2.resize(mask, tuple(size), interpolation=cv2.INTER_NEAREST)


def _text_box_height(font_scale: float) -> int:
    """Height (px) of the box :func:`~mvpose.visualise.overlay.draw_text` puts behind one line of text."""
    (_, th), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, font_scale, max(1, round(2 * font_scale)))
    return th + base + 2 * max(2, round(4 * font_scale))


class StageDrawer:
    """Draws one stage picture per call: a row per camera, a column per stage (:data:`PANELS`).

    ``cameras``: the full-resolution cameras of the images; ``height``: height of each tile in px.
    """

    def __init__(self, cameras: Sequence, height: int = DEFAULT_STAGE_HEIGHT):
        if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or height < 16:
            raise RenderError(f"the tile height must be a whole number of pixels >= 16, got {height!r}")
        self.cameras = list(cameras)
        if not self.cameras:
            raise RenderError("the stage pictures need at least one camera")
        self.height = int(height)
        self.scales = [self.height / c.height for c in self.cameras]
        self.tile_cameras = [c.scaled(s) for c, s in zip(self.cameras, self.scales, strict=True)]
        self.tile_sizes = [tuple(c.size) for c in self.tile_cameras]
        self.cell_width = max(w for w, _ in self.tile_sizes)
        self.header = max(16, round(0.09 * self.height))
        self.font_scale = self.header / 42.0
        self.header = max(self.header, _text_box_height(self.font_scale) + 2)
        self.label_band = _text_box_height(0.8 * self.font_scale) + 1
        width = len(PANELS) * self.cell_width
        total = self.header + self.label_band + len(self.cameras) * self.height
        self.size = (width + width % 2, total + total % 2)
        # Bones thick enough to tell the ranks' colours apart beside the joints' side colours.
        self.thickness = max(2, round(self.height / 160))
        self.radius = max(2, round(self.height / 240))

    # One panel each ------------------------------------------------------------------------------------------
    def _foreground(self, base: np.ndarray, segmentation: np.ndarray | None) -> np.ndarray:
        tile = base.copy()
        if segmentation is None:
            return self._note(tile, "no signal", WARNING_COLOUR)
        seg = _mask_to_tile(segmentation, (tile.shape[1], tile.shape[0]))
        draw_silhouette(tile, (seg == 255).astype(np.uint8), None, FOREGROUND_COLOUR, 0.55, 0.9, self.thickness)
        if (seg == _DISPUTED).any():
            draw_silhouette(tile, (seg == _DISPUTED).astype(np.uint8), None, DISPUTED_COLOUR, 0.55, 0.9, 1)
        return tile

    def _subject_mask(self, base: np.ndarray, mask: np.ndarray | None, roi: tuple | None, found: bool) -> np.ndarray:
        tile = _dim(base, 0.8)
        if mask is None:
            return self._note(tile, "not in view" if found else "no subject", WARNING_COLOUR)
        draw_silhouette(tile, mask, None, MASK_COLOUR, 0.6, 0.95, self.thickness)
        if roi is not None:
            x0, y0, x1, y1 = roi
            cv2.rectangle(tile, (x0, y0), (max(x0, x1 - 1), max(y0, y1 - 1)), ROI_COLOUR, 1, cv2.LINE_AA)
        return tile

    def _blobs(self, base: np.ndarray, c: int, features, grid) -> np.ndarray:
        from mvpose.preprocess.volume_carving import reproject_voxels

        tile = _dim(base, 0.6)
        cam = self.tile_cameras[c]
        vs = grid.voxel_size
        occupied = np.argwhere(features.occupancy)
        if len(occupied) == 0:
            return self._note(tile, "nothing carved", WARNING_COLOUR)
        draw_silhouette(
            tile, reproject_voxels(grid.index_to_world(occupied), vs, cam), None, OCCUPIED_COLOUR, 0.5, 0.6, 1
        )
        subject = features.subject
        for blob in features.blobs:
            if subject is not None and blob.label == subject.label:
                continue
            draw_silhouette(
                tile, reproject_voxels(grid.index_to_world(blob.voxels), vs, cam), None, OTHER_BLOB_COLOUR, 0.6, 0.9, 1
            )
        if subject is not None:
            every = reproject_voxels(grid.index_to_world(subject.voxels), vs, cam)
            draw_silhouette(tile, every, None, SUBJECT_LOW_COLOUR, 0.7, 0.9, 1)
            if len(subject.upper):
                upper = reproject_voxels(grid.index_to_world(subject.upper), vs, cam)
                draw_silhouette(tile, upper, None, SUBJECT_COLOUR, 0.7, 0.95, self.thickness)
        elif not features.blobs:
            self._note(tile, "no blob accepted", WARNING_COLOUR)
        return tile

    def _hypotheses(self, base: np.ndarray, c: int, mask: np.ndarray | None, skeletons, note: str) -> np.ndarray:
        tile = _dim(base, 0.75)
        if mask is not None:
            draw_silhouette(tile, mask, None, ROI_COLOUR, 0.0, 0.55, 1)
        if skeletons is None or len(skeletons) == 0:
            return self._note(tile, note, WARNING_COLOUR)
        camera, scale = self.cameras[c], self.scales[c]
        for k in range(len(skeletons) - 1, -1, -1):  # the best last, on top
            uv, vis = project_to_tile(camera, skeletons[k], scale)
            thick = self.thickness + (1 if k == 0 else 0)
            draw_skeleton(tile, uv, vis, thick, self.radius, bone_colour=RANK_COLOURS[k])
        return tile

    def _note(self, tile: np.ndarray, text: str, colour) -> np.ndarray:
        fs = 0.8 * self.font_scale
        return draw_text(tile, [(text, colour)], (0, max(0, tile.shape[0] - _text_box_height(fs))), fs)

    # The picture ---------------------------------------------------------------------------------------------
    def draw(
        self,
        images: Sequence[np.ndarray],
        features,
        grid,
        stages: Mapping[str, np.ndarray] | None,
        header: Sequence[tuple[str, tuple[int, int, int]]] = (),
    ) -> np.ndarray:
        """The picture of one frame set.

        ``images``: one BGR image per camera; ``features``: the frame's
        :class:`~mvpose.preprocess.foreground_features.FrameFeatures`; ``grid``: the carver's voxel grid;
        ``stages``: per stage name of :data:`HYPOTHESIS_STAGES` the (K, 8, 3) keypoints of its best K
        hypotheses (``None``: the frame was not estimated); ``header``: text segments for the top band.
        """
        if len(images) != len(self.cameras):
            raise RenderError(f"got {len(images)} images for {len(self.cameras)} cameras")
        width, height = self.size
        canvas = np.zeros((height, width, 3), np.uint8)
        skeletons = None
        if stages is not None:
            skeletons = {name: skeleton_points(kp) if len(kp) else kp for name, kp in stages.items()}
        found = features.subject is not None
        for c, (image, camera) in enumerate(zip(images, self.cameras, strict=True)):
            if image.shape[:2] != (camera.height, camera.width) or image.ndim != 3:
                raise RenderError(
                    f"camera {camera.name}: image is {image.shape[1]}x{image.shape[0]} but the camera is "
                    f"{camera.width}x{camera.height}; the images do not belong to these cameras"
                )
            size = self.tile_sizes[c]
            base = resize_to_tile(image, size)
            feat = features.cameras[c] if c < len(features.cameras) else None
            mask = mask_in_tile(feat, self.scales[c], size) if feat is not None else None
            roi = None
            if feat is not None:
                s = self.scales[c]
                x0, y0, x1, y1 = feat.roi_full
                roi = (round(s * x0), round(s * y0), round(s * x1), round(s * y1))
            panels = [
                self._foreground(base, features.segmentation[c]),
                self._subject_mask(base, mask, roi, found),
                self._blobs(base, c, features, grid),
            ]
            for name, _ in HYPOTHESIS_STAGES:
                if skeletons is None:
                    panels.append(self._hypotheses(base, c, mask, None, "not estimated"))
                else:
                    why = "none kept" if name in skeletons else "not run"
                    panels.append(self._hypotheses(base, c, mask, skeletons.get(name), why))
            y = self.header + self.label_band + c * self.height
            for p, panel in enumerate(panels):
                if p == 0:
                    draw_text(panel, [(camera.name, TEXT_COLOUR)], (0, 0), 0.8 * self.font_scale)
                x = p * self.cell_width + (self.cell_width - size[0]) // 2
                canvas[y : y + size[1], x : x + size[0]] = panel
        fs = 0.8 * self.font_scale
        for p, label in enumerate(PANELS):
            draw_text(canvas, [(label, TEXT_COLOUR)], (p * self.cell_width + 2, self.header), fs)
        if header:
            draw_text(canvas, header, (max(2, round(6 * self.font_scale)), 1), self.font_scale)
        return canvas


# -- inputs ---------------------------------------------------------------------------------------------------------


def _read_hypotheses(path: Path) -> tuple[dict, int | None, dict[int, object]]:
    """(settings, first frame, frame -> h5 group name) of a results folder's ``hypotheses.h5``."""
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise RenderError(f"{path} cannot be read ({exc}); it is damaged or not an HDF5 file") from None
    with h5:
        settings: dict = {}
        raw = h5.attrs.get("settings")
        if raw is not None:
            try:
                settings = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
            except ValueError:
                raise RenderError(f"{path}: its recorded settings are not readable; rerun `mvpose estimate`") from None
            if not isinstance(settings, dict):
                settings = {}
        first = h5.attrs.get("first_frame")
        first = int(first) if first is not None else None
        names = {}
        for name in h5.get("frames", {}):
            if name.isdigit():
                names[int(name)] = name
    return settings, first, names


def _stage_keypoints(path: Path, names: dict[int, str], frames: Sequence[int], model, k: int) -> dict[int, dict]:
    """frame -> stage name -> (K, 8, 3) keypoints of the best ``k`` hypotheses, for the ``frames`` stored."""
    import h5py

    from mvpose.body.kinematics import keypoints as body_keypoints

    out: dict[int, dict] = {}
    with h5py.File(path, "r") as h5:
        for f in frames:
            if f not in names:
                continue
            g = h5["frames"][names[f]]
            stages = {}
            for stage, _ in HYPOTHESIS_STAGES:
                key = f"stage_{stage}"
                if key not in g or "pose" not in g[key] or "root" not in g[key]:
                    continue
                pose = np.asarray(g[key]["pose"][:k], dtype=np.float64)
                root = np.asarray(g[key]["root"][:k], dtype=np.float64)
                if pose.ndim != 2 or pose.shape[1] != 13 or root.shape != (len(pose), 3):
                    raise RenderError(
                        f"{path}: frames/{names[f]}/{key} holds poses {pose.shape} and roots {root.shape}, "
                        f"not (K, 13) and (K, 3); the file is damaged, rerun `mvpose estimate`"
                    )
                good = np.isfinite(pose).all(axis=1) & np.isfinite(root).all(axis=1)
                pose, root = pose[good], root[good]
                stages[stage] = body_keypoints(model, pose, root) if len(pose) else np.zeros((0, 8, 3))
            out[f] = stages
    return out


def _library_scale(library, run: dict, results: Path) -> tuple[float, Path | None]:
    """The library's scale (px/m) and path: ``library``, else the one ``run.json`` names, else the default."""
    from mvpose.library.library_file import LibraryFile

    if library is None:
        named = run.get("library")
        if isinstance(named, str) and named:
            if Path(named).is_file():
                library = Path(named)
            else:
                warnings.warn(
                    f"{results / 'run.json'} names the library {named}, which is gone: the subject masks are "
                    f"drawn at {DEFAULT_LIBRARY_SCALE:g} px/m (pass the library with --library)",
                    RenderWarning,
                    stacklevel=3,
                )
    if library is None:
        return DEFAULT_LIBRARY_SCALE, None
    lib = LibraryFile.open(library, verify=False)
    try:
        scale = float(lib.config["exemplars"]["scale_px_per_m"])
    except (KeyError, TypeError, ValueError):
        raise RenderError(f"{library}: the library records no exemplar scale; rebuild it") from None
    if not (math.isfinite(scale) and scale > 0):
        raise RenderError(f"{library}: the library's exemplar scale {scale!r} is not a positive number; rebuild it")
    return scale, Path(library)


def _header(f: int, time_s: float, features, estimated: bool) -> list[tuple[str, tuple[int, int, int]]]:
    segments = [(f"frame {f}", TEXT_COLOUR), (f"{time_s:.2f} s", TEXT_COLOUR)]
    if features.subject is not None:
        x, y = features.subject.ground_xy
        segments.append((f"subject at ({x:.2f}, {y:.2f}) m", TEXT_COLOUR))
    else:
        segments.append(("no subject blob", WARNING_COLOUR))
    n = len(features.blobs)
    segments.append((f"{n} blob{'s' if n != 1 else ''}", TEXT_COLOUR))
    if not estimated:
        segments.append(("not estimated", WARNING_COLOUR))
    segments += [(label, colour) for label, colour in zip(("1st", "2nd", "3rd"), RANK_COLOURS, strict=True)]
    return segments


def render_stages(
    seq_dir: str | Path,
    results_dir: str | Path,
    *,
    out_dir: str | Path | None = None,
    frames: range | tuple[int | None, int | None] | slice | None = None,
    png_every: int = 1,
    library: str | Path | None = None,
    height: int | None = None,
    n_hypotheses: int = MAX_HYPOTHESES,
    body: str | Path | None = None,
    n_threads: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> StagesReport:
    """Draw what each stage saw for ``frames`` of ``seq_dir`` into ``out_dir/stages/frame_<NNNNNN>.png``.

    ``results_dir``: the results folder of ``mvpose estimate`` on ``seq_dir`` (its ``hypotheses.h5``).
    ``frames``: (start, stop) absolute 0-based frames, stop exclusive (``None``: the frames ``hypotheses.h5``
    holds); ``png_every``: every N-th of them from the first; older ``frame_*.png`` in ``stages/`` are
    removed first.  ``library``: the library file of the estimate, for its scale (default: the one
    ``run.json`` names, else :data:`DEFAULT_LIBRARY_SCALE`).  ``height``: tile height per camera in px
    (default :data:`DEFAULT_STAGE_HEIGHT`, or the tallest image's height when that is smaller).
    ``n_hypotheses``: how many of each stage's best to draw (1 to :data:`MAX_HYPOTHESES`).  ``body``:
    body-model TOML of the estimate (default: the results folder's ``body.toml``, else the generic body).
    ``n_threads``: threads of the pre-processing's cameras (the same pictures).  ``progress(done, total)`` is
    called after each pre-processed frame, the frames before the first drawn one included.
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.export.results_folder import results_body
    from mvpose.sequence.sequence_folder import open_sequence
    from mvpose.visualise.render_results import _check_estimated_on, _frame_range, _read_run

    results = Path(results_dir)
    if not results.is_dir():
        raise RenderError(f"results folder {results} does not exist; run `mvpose estimate --out {results}` first")
    if isinstance(png_every, bool) or int(png_every) != png_every or png_every < 1:
        raise RenderError(f"png_every must be a whole number of frames >= 1, got {png_every!r}")
    if isinstance(n_hypotheses, bool) or int(n_hypotheses) != n_hypotheses or not 1 <= n_hypotheses <= MAX_HYPOTHESES:
        raise RenderError(f"the hypotheses drawn per stage must be 1 to {MAX_HYPOTHESES}, got {n_hypotheses!r}")
    hyp_path = results / HYPOTHESES_FILE
    if not hyp_path.is_file():
        raise RenderError(
            f"{results}: no {HYPOTHESES_FILE}, so there are no stage hypotheses to draw; run `mvpose estimate "
            f"--seq SEQ --library LIB --out {results}` first (the cascade, not --method papf)"
        )
    run = _read_run(results)
    settings, first_frame, names = _read_hypotheses(hyp_path)
    config = settings.get("config", run.get("config"))
    prep = run_preprocess_config(config, str(hyp_path))
    if (run.get("preprocess_choice") or {}).get("switched_to_robust"):
        prep = prep.robust()  # the run found the plain pre-processing defeated (mvpose.estimate.preprocess_choice)
    start_xy = settings.get("start_xy")
    if first_frame is None:
        first = run.get("frames", {}).get("first") if isinstance(run.get("frames"), dict) else None
        first_frame = first if isinstance(first, int) and not isinstance(first, bool) else 0
    scale, library_path = _library_scale(library, run, results)
    model = load_body_model(results_body(results, body))
    out = Path(out_dir) if out_dir is not None else results

    seq = open_sequence(seq_dir)
    with seq:
        _check_estimated_on(run, results, seq)
        stored = np.array(sorted(names), dtype=np.int64)
        if frames is None and len(stored) == 0:
            raise RenderError(f"{hyp_path} holds no frame yet; give the frames to draw with --frames A:B")
        selected = _frame_range(frames, stored, seq.n_frames, seq.path)
        drawn = list(range(selected.start, selected.stop, int(png_every)))
        keypoints = _stage_keypoints(hyp_path, names, drawn, model, int(n_hypotheses))
        processed_from = first_frame if 0 <= first_frame <= selected.start else 0
        preprocessor = prep.preprocessor(seq, scale, n_threads=int(n_threads))
        if start_xy is not None and processed_from == first_frame:
            xy = np.asarray(start_xy, dtype=np.float64).reshape(-1)
            if xy.shape == (2,) and np.isfinite(xy).all():
                preprocessor.prior_xy = xy
        if height is None:
            height = min(DEFAULT_STAGE_HEIGHT, max(c.height for c in seq.cameras))
        drawer = StageDrawer(seq.cameras, height)
        png_dir = out / STAGES_FOLDER
        png_dir.mkdir(parents=True, exist_ok=True)
        for old in png_dir.glob("frame_*.png"):
            old.unlink()
        wanted = set(drawn)
        pngs: list[Path] = []
        n_subject = 0
        total = selected.stop - processed_from
        for done, (f, images) in enumerate(seq.iter_frames(processed_from, selected.stop), start=1):
            features = preprocessor.process(f, images)
            if f in wanted:
                n_subject += features.subject is not None
                stages = keypoints.get(f)
                header = _header(f, seq.frame_time(f), features, stages is not None)
                canvas = drawer.draw(images, features, preprocessor.carver.grid, stages, header)
                png = png_dir / f"frame_{f:06d}.png"
                if not cv2.imwrite(str(png), canvas):
                    raise RenderError(f"cannot write {png}; check that the folder is writable")
                pngs.append(png)
            if progress is not None:
                progress(done, total)
    return StagesReport(
        out_dir=out,
        frames=selected,
        processed_from=processed_from,
        png_files=tuple(pngs),
        size=drawer.size,
        library_scale=scale,
        library=library_path,
        n_subject=n_subject,
        n_estimated=len(keypoints),
    )
