import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from mvpose.motion.bvh import BvhError, parse_bvh, read_bvh, write_bvh
from tests.motion.conftest import SHARED_BVH, needs_shared

TINY = """HIERARCHY
ROOT hip
{
  OFFSET 100 100 100
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT a
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT b
    {
      OFFSET 5 0 0
      CHANNELS 2 Yposition Xrotation
      End Site
      {
        OFFSET 0 0 2
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.05
0 0 0 0 0 0  0 0 0  0 0
1 2 3 90 0 0  0 90 0  1 -90
"""


def test_tiny_closed_form():
    clip = parse_bvh(TINY)
    assert clip.joint_names == ("hip", "a", "b", "b_End")
    assert list(clip.parents) == [-1, 0, 1, 2]
    assert list(clip.end_site) == [False, False, False, True]
    assert clip.n_frames == 2 and clip.frame_rate == pytest.approx(20.0)
    rot, pos = clip.world_transforms()
    # Frame 0: root position channels replace the OFFSET; rest pose along the offsets.
    assert_allclose(pos[0], [[0, 0, 0], [0, 10, 0], [5, 10, 0], [5, 10, 2]], atol=1e-12)
    # Frame 1: Rz(90) at the root, Rx(90) at a, Yposition=1 replaces b's offset y, Rx(-90) at b.
    assert_allclose(pos[1], [[1, 2, 3], [-9, 2, 3], [-9, 7, 4], [-9, 7, 6]], atol=1e-12)
    assert_allclose(rot[1, 2], Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12)
    assert_allclose(clip.world_positions([1]), pos[1:], atol=0)


def test_rotation_order_is_intrinsic_in_channel_order():
    text = TINY.replace("1 2 3 90 0 0  0 90 0", "0 0 0 0 0 0  30 40 50")
    rot = parse_bvh(text).world_rotations([1])
    want = Rotation.from_euler("ZXY", [30, 40, 50], degrees=True).as_matrix()
    assert_allclose(rot[0, 1], want, atol=1e-12)


def test_write_read_round_trip(tmp_path):
    clip = parse_bvh(TINY)
    back = read_bvh(write_bvh(clip, tmp_path / "t.bvh"))
    assert back.joint_names == clip.joint_names and back.channels == clip.channels
    assert np.array_equal(back.motion, clip.motion) and np.array_equal(back.offsets, clip.offsets)


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("    OFFSET 0 10 0\n", "    OFFSET 0 10\n", "line 8: OFFSET needs 3"),
        ("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation", "line 9: CHANNELS says 4"),
        ("JOINT b\n    {", "JOINT b\n    (", "line 11: expected '{'"),
        ("1 2 3 90 0 0  0 90 0  1 -90", "1 2 3 90 0 0  0 90 0  1", "line 24: motion row has 10"),
        ("1 2 3 90 0 0  0 90 0  1 -90\n", "", "truncated motion"),
        ("Frame Time: 0.05", "Frame Time: x", "line 22"),
        ("MOTION", "MOTIONS", "no MOTION section"),
    ],
)
def test_malformed(old, new, match):
    assert old in TINY
    with pytest.raises(BvhError, match=match):
        parse_bvh(TINY.replace(old, new), "bad.bvh")


def test_missing_file(tmp_path):
    with pytest.raises(BvhError, match="not found"):
        read_bvh(tmp_path / "nope.bvh")


def _naive_positions(clip, frame):
    """Per-frame 4x4 chains with scipy rotations (independent of the vectorised FK)."""
    world = []
    for j in range(clip.n_joints):
        t = clip.offsets[j].copy()
        order, angles = "", []
        s = clip.channel_start[j]
        for k, ch in enumerate(clip.channels[j]):
            v = clip.motion[frame, s + k]
            if ch.endswith("position"):
                t["XYZ".index(ch[0])] = v
            else:
                order += ch[0]
                angles.append(v)
        m = np.eye(4)
        if order:
            m[:3, :3] = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        m[:3, 3] = t
        p = clip.parents[j]
        world.append(m if p < 0 else world[p] @ m)
    return np.array([w[:3, 3] for w in world])


@needs_shared
@pytest.mark.shared_data
@pytest.mark.parametrize(
    "name",
    [
        "dataset-1_bow_normal_001",
        "dataset-2_wave-left-hand_elderly_001",
        "dataset-2_walk_normal_001",
    ],
)
def test_shared_takes(name):
    path = SHARED_BVH / f"{name}.bvh"
    text = path.read_text()
    clip = read_bvh(path)
    frames = int(text.split("Frames:")[1].split()[0])
    assert clip.n_frames == frames and clip.frame_time == pytest.approx(0.0333333)
    assert all(len(c) == 6 for c, e in zip(clip.channels, clip.end_site, strict=True) if not e)
    pos = clip.world_positions()
    # Position channels of non-root joints equal the OFFSETs: bone lengths constant = |OFFSET|.
    for j in range(clip.n_joints):
        p = clip.parents[j]
        if p < 0 or clip.joint_names[j] == "Hips":
            continue
        lengths = np.linalg.norm(pos[:, j] - pos[:, p], axis=-1)
        assert_allclose(lengths, np.linalg.norm(clip.offsets[j]), atol=1e-4)
    for f in np.linspace(0, clip.n_frames - 1, 5).astype(int):
        assert_allclose(pos[f], _naive_positions(clip, f), atol=1e-6)
