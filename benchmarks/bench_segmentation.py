"""Segmentation and subject selection (§3.3) against the simulator's truth masks.

For each sequence folder written with ``truth_masks = true`` (``configs/sim/hard.toml``), runs the
pre-processing of ``mvpose estimate`` (the ``[preprocess]`` table of ``--config``) frame by frame and prints,
averaged over frames and cameras: the share of the image labelled foreground; the share of the image labelled
foreground where the truth is the static scene (false foreground: noise, shadows, ghosts) and where it is
anything but the subject (that plus bystanders, the train, the passing object); the share of the subject's
pixels labelled foreground; how often the selected blob is the subject (its ground position within 0.4 m of
the true root) and the frames the health check flags.  It prints, it never asserts.

    .venv/bin/python benchmarks/bench_segmentation.py out/hard/sim/hard01-gestures --config configs/estimate/fast.toml
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import cv2
import numpy as np

from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.preprocess.foreground_features import Preprocessor
from mvpose.sequence.pose_table import read_pose_table
from mvpose.sequence.sequence_folder import open_sequence


def _preprocessor(seq, config, overrides: dict) -> Preprocessor:
    """The pre-processor ``SingleFramePipeline`` builds from ``config`` (at a nominal library scale)."""
    from mvpose.preprocess.blobs import BlobCriteria

    names = {f.name for f in dataclasses.fields(config.preprocess)}
    p = dataclasses.replace(config.preprocess, **{k: v for k, v in overrides.items() if k in names})
    extra = {k: v for k, v in overrides.items() if k not in names}  # SegmentationConfig fields
    return Preprocessor.from_sequence(
        seq,
        60.0,
        segmentation=dataclasses.replace(p.segmentation(), **extra),
        frame_rate=seq.frame_rate,
        criteria=BlobCriteria.for_upper_body(p.h_torso_cm / 100.0),
        voxel_size=p.voxel_size_m,
        n_threads=2,
        consistent_subject=p.consistent_subject,
        health_limits=p.health_limits(),
    )


def measure(folder: Path, config, frames: range | None, overrides: dict, tolerance_px: int = 2) -> dict:
    gt = read_pose_table(folder / "groundtruth.csv")
    with open_sequence(folder) as seq:
        start = time.perf_counter()
        pre = _preprocessor(seq, config, overrides)
        build = time.perf_counter() - start
        frames = frames or range(seq.n_frames)
        grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * tolerance_px + 1,) * 2)
        rows = []
        seconds = []
        for f, images in seq.iter_frames(frames.start, frames.stop):
            t = time.perf_counter()
            ff = pre.process(f, images)
            seconds.append(time.perf_counter() - t)
            root = gt.root[(gt.frame == f) & (gt.person == 0)][0]
            per_cam = []
            for c, name in enumerate(seq.camera_names):
                seg = ff.segmentation[c]
                truth = cv2.imread(str(folder / "truth" / name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
                if seg is None or truth is None:
                    continue
                if truth.shape != seg.shape:
                    truth = cv2.resize(truth, seg.shape[::-1], interpolation=cv2.INTER_NEAREST)
                fg = seg == 255  # definite foreground (DISPUTED pixels, 128, are counted apart)
                subject = truth == 255
                near = cv2.dilate(subject.astype(np.uint8), grow) > 0
                moving = cv2.dilate((truth != 0).astype(np.uint8), grow) > 0
                per_cam.append(
                    (
                        fg.mean(),
                        (fg & ~moving).mean(),
                        (fg & ~near).mean(),
                        (fg & subject).sum() / max(subject.sum(), 1),
                        (seg == 128).mean(),
                    )
                )
            pc = np.array(per_cam)
            chosen = ff.subject
            err = float(np.linalg.norm(chosen.ground_xy - root[:2])) if chosen is not None else np.inf
            health = getattr(ff, "health", None)
            rows.append(
                {
                    "frame": f,
                    "fg": pc[:, 0].mean(),
                    "false_static": pc[:, 1].mean(),
                    "false_all": pc[:, 2].mean(),
                    "recall": pc[:, 3].mean(),
                    "disputed": pc[:, 4].mean(),
                    "subject_m": err,
                    "n_blobs": len(ff.blobs),
                    "flagged": bool(health is not None and not health.ok),
                    "reasons": [] if health is None else list(health.reasons),
                    "volume_m3": float(ff.occupancy.sum()) * pre.grid.voxel_size**3,
                }
            )

    def mean(key):
        return float(np.mean([r[key] for r in rows]))

    return {
        "sequence": folder.name,
        "frames": len(rows),
        "build_s": build,
        "mode": pre.background.mode,
        "s_per_frame": float(np.mean(seconds[1:] if len(seconds) > 1 else seconds)),
        "foreground": mean("fg"),
        "false_static": mean("false_static"),
        "false_all": mean("false_all"),
        "subject_recall": mean("recall"),
        "disputed": mean("disputed"),
        "subject_selected": float(np.mean([r["subject_m"] < 0.4 for r in rows])),
        "blobs": mean("n_blobs"),
        "volume_m3": mean("volume_m3"),
        "flagged": int(sum(r["flagged"] for r in rows)),
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sequences", nargs="+", type=Path)
    ap.add_argument("--config", type=Path, default=None, help="estimate configuration ([preprocess] is used)")
    ap.add_argument("--frames", default=None, help="A:B")
    ap.add_argument("--json", type=Path, default=None, help="write the per-frame figures here")
    ap.add_argument(
        "--set", action="append", default=[], help="[preprocess] or SegmentationConfig field=value (TOML value)"
    )
    args = ap.parse_args()
    import tomllib

    overrides = {k: tomllib.loads(f"v = {v}")["v"] for k, v in (item.split("=", 1) for item in args.set)}
    config = load_estimate_config(args.config)
    frames = None
    if args.frames:
        a, b = (int(v) for v in args.frames.split(":"))
        frames = range(a, b)
    results = []
    print("sequence | frames | fg % | false fg (static) % | false fg (all but subject) % | subject recall % | "
          "subject selected % | disputed % | blobs | volume m3 | flagged | s/frame")  # fmt: skip
    for folder in args.sequences:
        r = measure(folder, config, frames, overrides)
        results.append(r)
        print(
            f"{r['sequence']} | {r['frames']} | {100 * r['foreground']:.2f} | {100 * r['false_static']:.2f} | "
            f"{100 * r['false_all']:.2f} | {100 * r['subject_recall']:.1f} | {100 * r['subject_selected']:.0f} | "
            f"{100 * r['disputed']:.2f} | "
            f"{r['blobs']:.1f} | {r['volume_m3']:.2f} | {r['flagged']} | {r['s_per_frame']:.3f} "
            f"({r['mode']}, built in {r['build_s']:.1f} s)",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float))


if __name__ == "__main__":
    main()
