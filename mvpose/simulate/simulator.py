"""``mvpose simulate``: synthetic multi-view sequences with exact ground truth.

For each sequence of the configuration: a fixed calibrated camera rig over a
textured platform (environment), an actor whose body differs from the
estimator's generic model, a motion (procedural, or motion capture retargeted
onto the actor), background people and a passing train, lighting drift and
steps, cast shadows and sensor noise.  Frames are rendered per camera,
written as videos (or PNG frames) together with the calibration, empty-scene
plates, ``groundtruth.csv`` and ``sequence.toml`` (docs/contracts.md, "Sequence folder").

Everything is drawn from the configuration seed: the same seed and settings
give identical ground truth and images.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mvpose import __version__
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import ConfigError, MvposeError
from mvpose.motion.clip import MotionClip, resample
from mvpose.motion.procedural import ACTIVITIES, generate_motion
from mvpose.sequence.pose_table import PoseTable, write_pose_table
from mvpose.simulate.actors import OUTFITS, Actor, Outfit, make_actor
from mvpose.simulate.camera_rig import (
    ACTING_RADIUS_M,
    CALIBRATION_ACTING_RADIUS_M,
    build_camera_rig,
    check_subject_in_view,
)
from mvpose.simulate.clutter import apply_clutter
from mvpose.simulate.compression import compress_frame
from mvpose.simulate.distractors import DistractorConfig, Distractors
from mvpose.simulate.environment import EnvironmentConfig, build_environment, render_environment
from mvpose.simulate.lighting import LightingConfig, LightingSchedule
from mvpose.simulate.sensor_noise import NoisePool, SensorNoiseConfig, finish_frame
from mvpose.simulate.sequence_writer import SequenceWriter, contact_sheet
from mvpose.simulate.shadows import ShadowCaster
from mvpose.simulate.sim_config import SequenceSpec, SimulationConfig
from mvpose.simulate.subject_render import SubjectModel, render_subject

#: Labels of the truth masks (``SimulationConfig.truth_masks``): the subject, and any other moving thing.
TRUTH_SUBJECT = 255
TRUTH_OTHER = 128
#: Where the extra foreground persons of multi-person scenes act (x, y), metres, from the subject's start.
EXTRA_PERSON_CENTRES = ((0.9, 0.9), (-0.9, -0.6))
PREVIEW_FRAMES = 4

ProgressCallback = Callable[[str, int, int], None]


@dataclass(frozen=True)
class SequenceSummary:
    """What was written for one sequence."""

    name: str
    path: Path
    n_frames: int
    n_persons: int
    motion_sources: tuple[str, ...]
    actor_deviation_cm: float
    seconds: float
    skipped: bool = False
    preview: Path | None = None


@dataclass
class _Person:
    actor: Actor
    subject: SubjectModel
    motion: MotionClip


def validate_activities(config: SimulationConfig, source: str = "configuration") -> None:
    """Raise ConfigError naming the sequence and the unknown activity names."""
    for s in config.sequences:
        bad = [a for a in s.activities if a not in ACTIVITIES]
        if bad:
            raise ConfigError(
                f"{source}: sequence {s.name!r} has unknown activities {', '.join(bad)}; "
                f"known activities are: {', '.join(ACTIVITIES)}"
            )


def _sequence_seed(config: SimulationConfig, index: int, spec: SequenceSpec) -> int:
    return int(np.random.default_rng([config.seed, index, spec.seed_offset]).integers(2**31 - 1))


def _fit_duration(clip: MotionClip, n_frames: int) -> MotionClip:
    """Trim a clip to n_frames, or hold its last frame when it is shorter."""
    idx = np.minimum(np.arange(n_frames), clip.n_frames - 1)
    return dataclasses.replace(
        MotionClip(clip.frame_rate, clip.poses[idx], clip.roots[idx], clip.legs[idx], clip.source)
    )


def _mocap_motion(
    takes: list[Path], actor: Actor, centre, heading: float, n_frames: int, frame_rate: float, rng: np.random.Generator
) -> MotionClip:
    """Motion capture takes retargeted onto the actor, joined with short cross-fades, at frame_rate."""
    from mvpose.motion.bvh import read_bvh
    from mvpose.motion.retarget import retarget_bvh

    pieces: list[MotionClip] = []
    total = 0
    fade = max(2, round(0.4 * frame_rate))
    order = rng.permutation(len(takes))
    k = 0
    while total < n_frames:
        take = takes[int(order[k % len(order)])]
        k += 1
        fitted = resample(retarget_bvh(read_bvh(take), actor.body, centre=centre, heading=heading), frame_rate)
        clip = MotionClip(frame_rate, fitted.poses, fitted.roots, fitted.legs, str(take.name))
        if pieces:
            prev = pieces[-1]
            # Start the next take where the last ended: same place, same heading, cross-fade the pose.
            shift = prev.roots[-1] - clip.roots[0]
            shift[2] = 0.0
            poses = np.unwrap(clip.poses, axis=0)
            poses[:, 2] += np.round((prev.poses[-1, 2] - poses[0, 2]) / (2 * np.pi)) * 2 * np.pi
            w = np.clip(np.arange(clip.n_frames) / fade, 0.0, 1.0)[:, None]
            poses = (1 - w) * prev.poses[-1] + w * poses
            roots = clip.roots + shift
            roots = (1 - w) * prev.roots[-1] + w * roots
            legs = clip.legs + shift
            legs = (1 - w[:, :, None, None]) * prev.legs[-1] + w[:, :, None, None] * legs
            clip = MotionClip(frame_rate, poses, roots, legs, clip.source)
        pieces.append(clip)
        total += clip.n_frames
        if k > 50:
            raise MvposeError("motion capture takes are too short to fill the sequence")
    joined = MotionClip(
        frame_rate,
        np.concatenate([p.poses for p in pieces]),
        np.concatenate([p.roots for p in pieces]),
        np.concatenate([p.legs for p in pieces]),
        "+".join(p.source for p in pieces),
    )
    return _fit_duration(joined, n_frames)


def _make_persons(
    config: SimulationConfig, spec: SequenceSpec, seed: int, n_frames: int, mocap_takes: list[Path] | None
) -> list[_Person]:
    rng = np.random.default_rng([seed, 11])
    persons = []
    walk_radius = CALIBRATION_ACTING_RADIUS_M if config.cameras.calibration else ACTING_RADIUS_M
    for p in range(1 + spec.extra_persons):
        actor = make_actor(spec.actor + 17 * p, config.seed, config.actor_deviation_cm)
        outfit = OUTFITS[(spec.outfit + 2 * p) % len(OUTFITS)]
        offset = (0.0, 0.0) if p == 0 else EXTRA_PERSON_CENTRES[p - 1]
        centre = (spec.start_xy[0] + offset[0], spec.start_xy[1] + offset[1])
        heading = float(rng.uniform(-np.pi, np.pi))
        if p == 0 and not isinstance(spec.heading_deg, str):
            heading = float(np.radians(spec.heading_deg))
        if mocap_takes:
            motion = _mocap_motion(mocap_takes, actor, centre, heading, n_frames, config.frame_rate, rng)
        else:
            activities = spec.activities if p == 0 else None
            motion = generate_motion(
                int(rng.integers(2**31 - 1)),
                (n_frames - 1) / config.frame_rate,
                config.frame_rate,
                activities=activities or None,
                start_position=centre,
                start_heading=heading,
                model=actor.body,
                area_radius=walk_radius if p == 0 else 0.5,
            )
            motion = _fit_duration(motion, n_frames)
        persons.append(_Person(actor, SubjectModel.build(actor, outfit, body=config.effects.subject_body), motion))
    return persons


def _detector_errors(config: SimulationConfig):
    """The simulated detector of ``[keypoints2d]`` (checked before anything is rendered), None when off."""
    from mvpose.keypoints2d.simulated import DetectorErrors

    k = config.keypoints2d
    if not k.write:
        return None
    return DetectorErrors(**{f.name: getattr(k, f.name) for f in dataclasses.fields(DetectorErrors)})


def _write_detections(folder: Path, config, spec, seed, cameras, gt: PoseTable, n_persons: int, errors) -> None:
    """``folder/keypoints2d/``: every person's ground truth seen by the simulated detector (blacked-out views
    see nobody), drawn from the sequence seed."""
    from mvpose.keypoints2d.simulated import simulate_detections, write_simulated_detections

    n_frames = len(gt) // n_persons
    kp = gt.keypoints.reshape(n_frames, n_persons, *gt.keypoints.shape[1:])
    t = np.arange(n_frames) / config.frame_rate
    blank = np.zeros((n_frames, len(cameras)), dtype=np.bool_)
    blank[:, list(spec.blackout_cameras)] = ((spec.blackout_s[0] <= t) & (t < spec.blackout_s[1]))[:, None]
    rng = np.random.default_rng([seed, 29])
    dets = simulate_detections(cameras, kp, config.keypoints2d.skeleton, errors, rng=rng, blank=blank)
    write_simulated_detections(folder / "keypoints2d", dets)


def camouflaged(outfit: Outfit, scene_rgb: np.ndarray, amount: float) -> Outfit:
    """``outfit`` with its clothing colours (shirt, pattern, trousers, shoes) moved ``amount`` of the way
    towards ``scene_rgb`` (3,), the scene's mean linear RGB; skin and hair stay."""
    target = np.asarray(scene_rgb, np.float64)

    def towards(colour):
        return tuple(float(v) for v in (1.0 - amount) * np.asarray(colour) + amount * target)

    return dataclasses.replace(
        outfit,
        shirt=towards(outfit.shirt),
        pattern=towards(outfit.pattern),
        trousers=towards(outfit.trousers),
        shoes=towards(outfit.shoes),
    )


def _passing_object(camera: PinholeCamera, duration: float, seed: int, on: bool) -> dict:
    """DistractorConfig fields of the passing object: it crosses ``camera``'s view 1.4 m in front of it, across
    the camera's ground direction to the origin, at a time drawn from ``seed`` within the sequence."""
    if not on:
        return {}
    to_origin = -np.asarray(camera.centre[:2], np.float64)
    to_origin /= max(np.linalg.norm(to_origin), 1e-9)
    centre = np.asarray(camera.centre[:2]) + 1.4 * to_origin
    heading = np.degrees(np.arctan2(to_origin[0], -to_origin[1]))
    when = float(np.random.default_rng([seed, 6]).uniform(0.35, 0.65)) * duration
    return {
        "passing_object": True,
        "object_centre_xy": (float(centre[0]), float(centre[1])),
        "object_heading_deg": float(heading),
        "object_time_s": when,
    }


def _shadow_points(kp: np.ndarray, legs: np.ndarray) -> np.ndarray:
    return np.concatenate([kp, legs.reshape(-1, 3), 0.5 * (kp[0] + legs[:, 0])])


def simulate_sequence(
    config: SimulationConfig,
    index: int,
    out_dir: Path,
    *,
    mocap_takes: list[Path] | None = None,
    images: bool = False,
    preview: bool = False,
    progress: ProgressCallback | None = None,
) -> SequenceSummary:
    """Render and write sequence ``index`` of ``config`` into ``out_dir/<name>/``."""
    start = time.perf_counter()
    spec = config.sequences[index]
    seed = _sequence_seed(config, index, spec)
    fx = config.effects
    n_frames = max(1, round(spec.duration_s * config.frame_rate))
    duration = n_frames / config.frame_rate
    cameras: list[PinholeCamera] = build_camera_rig(config.cameras, config.seed)
    detector = _detector_errors(config)
    persons = _make_persons(config, spec, seed, n_frames, mocap_takes)

    env_cfg = EnvironmentConfig(
        seed=config.seed, textures=fx.textures, pillars=fx.props, benches=fx.props, kiosk=fx.props
    )
    env = build_environment(env_cfg)
    distractors = None
    if fx.distractor_people > 0 or fx.train or fx.bystanders > 0 or fx.passing_object:
        distractors = Distractors(
            DistractorConfig(
                seed=seed,
                n_people=fx.distractor_people,
                train=fx.train,
                train_time_s=float(np.random.default_rng([seed, 5]).uniform(0.1, 0.6)) * duration,
                textures=fx.textures,
                n_bystanders=fx.bystanders,
                bystander_distance_m=fx.bystander_distance_m,
                **_passing_object(cameras[0], duration, seed, fx.passing_object),
            ),
            duration,
            env_cfg,
        )
    lighting = LightingSchedule(
        LightingConfig(
            seed=seed,
            drift=fx.lighting_drift,
            n_steps=fx.lighting_steps,
            drift_amplitude=fx.lighting_drift_amplitude,
            step_size=fx.lighting_step_size,
            step_sign=fx.lighting_step_sign,
        ),
        duration,
    )
    noise = SensorNoiseConfig(seed=seed, sigma=fx.noise_sigma, shot=3e-4 if fx.noise_sigma > 0 else 0.0)
    statics = [render_environment(env, cam) for cam in cameras]
    if config.cameras.calibration:  # the cameras of a file: they must see the subject where it starts
        check_subject_in_view(cameras, spec.start_xy, [depth for _, depth, _ in statics])
    if fx.clutter > 0:
        for cam, (colour, depth, _) in zip(cameras, statics, strict=True):
            apply_clutter(colour, depth, cam, fx.clutter, fx.clutter_cell_m, config.seed)
    if fx.camouflage > 0:
        scene = np.mean([colour.reshape(-1, 3).mean(axis=0) for colour, _, _ in statics], axis=0)
        for person in persons:
            person.subject = dataclasses.replace(
                person.subject, outfit=camouflaged(person.subject.outfit, scene, fx.camouflage)
            )
    shadows = [ShadowCaster(cam, ids, env.light_unit) for cam, (_, _, ids) in zip(cameras, statics, strict=True)]

    writer = SequenceWriter(out_dir / spec.name, cameras, config.frame_rate, images=images)
    try:
        pools = [NoisePool(noise, (cam.height, cam.width), c) for c, cam in enumerate(cameras)]
        # Plates are a separate exposure of the empty scene: a frame index no sequence frame uses.
        if spec.plates:
            plates = [
                finish_frame(colour, lighting.gain(0.0), pools[c], 10**9) for c, (colour, _, _) in enumerate(statics)
            ]
            writer.write_background(plates)
        rows: dict[str, list] = {"frame": [], "time": [], "person": [], "pose": [], "root": [], "keypoints": []}
        preview_at = set(np.linspace(0, n_frames - 1, PREVIEW_FRAMES).round().astype(int).tolist())
        preview_frames: list[list[np.ndarray]] = []
        buffers = [[None] * len(cameras) for _ in persons]
        for f in range(n_frames):
            t = f / config.frame_rate
            posed = []
            for p, person in enumerate(persons):
                m = person.motion
                T, kp = person.subject.part_transforms(m.poses[f], m.roots[f], m.legs[f])
                posed.append((T, kp, m.legs[f]))
                rows["frame"].append(f)
                rows["time"].append(t)
                rows["person"].append(p)
                rows["pose"].append(m.poses[f])
                rows["root"].append(m.roots[f])
                rows["keypoints"].append(kp)
            shadow_pts = [_shadow_points(kp, legs) for _, kp, legs in posed]
            if distractors is not None:
                shadow_pts += distractors.people_points(t)
            frame_images = []
            frame_truth = []
            for c, cam in enumerate(cameras):
                colour = statics[c][0].copy()
                depth = statics[c][1].copy()
                truth = np.zeros(depth.shape, np.uint8) if config.truth_masks else None
                if fx.shadows:
                    shadows[c].apply(colour, shadow_pts)
                if distractors is not None:
                    moved = distractors.composite(cam, t, colour, depth)
                    if truth is not None:
                        truth[moved] = TRUTH_OTHER
                for p, person in enumerate(persons):
                    layer, buffers[p][c] = render_subject(
                        person.subject,
                        posed[p][0],
                        cam,
                        env.light_unit,
                        ambient=env_cfg.ambient,
                        textures=fx.textures,
                        out=buffers[p][c],
                    )
                    x0, y0, x1, y1 = layer.bbox
                    if x1 > x0 and y1 > y0:
                        d = depth[y0:y1, x0:x1]
                        front = layer.mask & (layer.depth < d)
                        colour[y0:y1, x0:x1][front] = layer.colour[front]
                        d[front] = layer.depth[front]
                        if truth is not None:
                            truth[y0:y1, x0:x1][front] = TRUTH_SUBJECT if p == 0 else TRUTH_OTHER
                finished = finish_frame(colour, lighting.gain(t), pools[c], f)
                frame_images.append(compress_frame(finished, fx.lossy_quality))
                frame_truth.append(truth)
            if spec.blackout_cameras and spec.blackout_s[0] <= t < spec.blackout_s[1]:
                for c in spec.blackout_cameras:
                    frame_images[c] = np.zeros_like(frame_images[c])
            writer.write_frame(frame_images)
            if config.truth_masks:
                writer.write_truth(frame_truth)
            if preview and f in preview_at:
                preview_frames.append(frame_images)
            if progress is not None:
                progress(spec.name, f + 1, n_frames)
        gt = PoseTable(
            frame=np.array(rows["frame"]),
            time=np.array(rows["time"]),
            person=np.array(rows["person"]),
            pose=np.array(rows["pose"]),
            root=np.array(rows["root"]),
            keypoints=np.array(rows["keypoints"]),
        )
        info = {
            "frame_rate": float(config.frame_rate),
            "up_axis": "+Z",
            "floor_height": 0.0,
            "notes": f"synthetic sequence written by mvpose {__version__} simulate",
            "simulation": {
                "mvpose_version": __version__,
                "seed": int(config.seed),
                "sequence_seed": seed,
                "sequence_index": int(index),
                "n_frames": int(n_frames),
                "motion_sources": [p.motion.source for p in persons],
                "actor_deviation_cm": [round(p.actor.deviation_cm, 4) for p in persons],
                "actor_body": [p.actor.body.to_dict() for p in persons],
                "settings": config.to_dict() | {"sequences": [dataclasses.asdict(spec)]},
            },
        }
        sheet_path = None

        def extra(folder: Path) -> None:
            write_pose_table(folder / "groundtruth.csv", gt)
            if detector is not None:
                _write_detections(folder, config, spec, seed, cameras, gt, len(persons), detector)
            if preview and preview_frames:
                sheet = contact_sheet(
                    preview_frames,
                    sorted(preview_at),
                    [c.name for c in cameras],
                    f"{spec.name}: {', '.join(p.motion.source for p in persons)}",
                )
                cv2.imwrite(str(folder / "preview.png"), sheet)

        path = writer.finish(info, extra)
        if preview:
            sheet_path = path / "preview.png"
    except BaseException:
        writer.abort()
        raise
    return SequenceSummary(
        spec.name,
        path,
        n_frames,
        len(persons),
        tuple(p.motion.source for p in persons),
        persons[0].actor.deviation_cm,
        time.perf_counter() - start,
        preview=sheet_path,
    )


def simulate(
    config: SimulationConfig,
    out_dir: str | Path,
    *,
    motion_bvh: str | Path | None = None,
    images: bool = False,
    preview: bool = False,
    overwrite: bool = False,
    n_jobs: int = 1,
    progress: ProgressCallback | None = None,
    only: Collection[str] | None = None,
) -> list[SequenceSummary]:
    """Write every sequence of ``config`` under ``out_dir``; finished sequences are kept and skipped.

    ``only``: names of the sequences to write (all when None).  Each keeps its place in ``config`` (its seed
    and motion depend on it), so a sequence written alone is the one the whole preset writes.

    ``motion_bvh``: a folder of BVH takes; its benchmark split (see
    :func:`mvpose.motion.takes.split_takes`) animates the subjects instead of
    the procedural generator.  ``n_jobs`` > 1 renders sequences in parallel
    processes (joblib); ``progress(name, frames_done, n_frames)`` is called
    as frames finish (per sequence when parallel).
    """
    validate_activities(config)
    if only is not None:
        names = [spec.name for spec in config.sequences]
        missing = [n for n in only if n not in names]
        if missing:
            raise ConfigError(f"no sequence named {', '.join(missing)} in this preset; it has: {', '.join(names)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    takes = None
    if motion_bvh is not None:
        from mvpose.motion.takes import split_takes

        takes, training = split_takes(motion_bvh)
        write_motion_split(out / "motion_split.toml", motion_bvh, takes, training)
    wanted = [i for i, spec in enumerate(config.sequences) if only is None or spec.name in only]
    todo, summaries = [], {}
    for i in wanted:
        spec = config.sequences[i]
        done = out / spec.name
        if done.is_dir() and (done / "sequence.toml").is_file() and not overwrite:
            summaries[i] = SequenceSummary(spec.name, done, 0, 0, (), 0.0, 0.0, skipped=True)
        else:
            todo.append(i)
    kwargs = {"mocap_takes": takes, "images": images, "preview": preview}
    if n_jobs == 1 or len(todo) <= 1:
        for i in todo:
            summaries[i] = simulate_sequence(config, i, out, progress=progress, **kwargs)
    else:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(_indexed)(config, i, out, kwargs) for i in todo
        )
        for i, summary in results:
            summaries[i] = summary
            if progress is not None:
                progress(summary.name, summary.n_frames, summary.n_frames)
    return [summaries[i] for i in wanted]


def write_motion_split(path: Path, bvh_dir, benchmark: list[Path], training: list[Path]) -> None:
    """Record which takes animate the benchmark and which are kept for training the motion model."""
    from mvpose.config.toml_writer import toml_text
    from mvpose.motion.takes import BENCHMARK_STYLES

    path.write_text(
        toml_text(
            {
                "bvh_dir": str(bvh_dir),
                "rule": f"benchmark = takes whose style is one of {sorted(BENCHMARK_STYLES)}; training = the rest",
                "benchmark": [p.name for p in benchmark],
                "training": [p.name for p in training],
            }
        )
    )


def _indexed(config, i, out, kwargs):
    return i, simulate_sequence(config, i, out, **kwargs)
