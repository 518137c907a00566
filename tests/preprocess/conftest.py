"""Fixtures: a tiny simulated sequence (3 cameras, 320x240, distractors and train) and its subject silhouettes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mvpose.sequence.pose_table import read_pose_table
from mvpose.simulate.sim_config import simulation_config_from_dict

SHARED_TRIAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose2sim-balancing"

SIM = {
    "seed": 7,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {"distractor_people": 2, "train": True, "lighting_steps": 1},
    "sequences": [{"name": "pre", "actor": 1, "outfit": 2, "duration_s": 0.3, "activities": ["wave_right"]}],
}


@pytest.fixture(scope="session")
def sim_config():
    return simulation_config_from_dict(SIM, "preprocess-test.toml")


@pytest.fixture(scope="session")
def sim_sequence(sim_config, tmp_path_factory):
    """Path of the simulated sequence folder (PNG frames, plates, ground truth)."""
    from mvpose.simulate.simulator import simulate

    (summary,) = simulate(sim_config, tmp_path_factory.mktemp("pre"), images=True)
    return summary.path


def subject_silhouettes(config, seq_path: Path, cameras, h_min: float = 0.70):
    """Per frame, per camera: (full-body mask, mask of the body surface above ``h_min`` metres).

    The simulator's subject (actor, outfit, motion including the legs) is rebuilt from the
    configuration and rendered; a pixel is "above" when its visible surface point is above h_min.
    """
    from mvpose.render.rasterize import render_silhouette
    from mvpose.simulate.simulator import _make_persons, _sequence_seed

    spec = config.sequences[0]
    n_frames = max(1, round(spec.duration_s * config.frame_rate))
    (person,) = _make_persons(config, spec, _sequence_seed(config, 0, spec), n_frames, None)
    gt = read_pose_table(seq_path / "groundtruth.csv")
    out = []
    for f in range(n_frames):
        m = person.motion
        np.testing.assert_allclose(m.roots[f], gt.root[f], atol=1e-6)  # the rebuilt motion is the written one
        T, _ = person.subject.part_transforms(m.poses[f], m.roots[f], m.legs[f])
        per_cam = []
        for cam in cameras:
            r = render_silhouette(person.subject.mesh, T, cam)
            full = r.mask > 0
            ys, xs = np.nonzero(full)
            _, dirs = cam.pixel_rays(np.column_stack([xs, ys]).astype(np.float64))
            world = cam.centre + dirs * (r.depth[ys, xs] / (dirs @ cam.R[2]))[:, None]
            above = np.zeros_like(full)
            above[ys, xs] = world[:, 2] >= h_min
            per_cam.append((full, above))
        out.append(per_cam)
    return out, gt
