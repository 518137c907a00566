from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from mvpose.errors import CalibrationError, SequenceError
from mvpose.sequence import SequenceWarning, open_sequence
from tests.sequence.synthetic import build_sequence, decode_frame, write_image_folder, write_video


def test_video_sequence_streams_synchronised(video_sequence_dir):
    with open_sequence(video_sequence_dir) as seq:
        assert seq.camera_names == ["cam_01", "cam_02", "cam_03"]
        assert seq.media_names == ["cam01", "cam02", "cam03"]
        assert seq.n_frames == 12 and len(seq) == 12 and seq.n_cameras == 3
        assert seq.frame_rate == pytest.approx(25.0)
        assert [c.size for c in seq.cameras] == [(64, 48)] * 3
        assert seq.groundtruth_path is None
        seen = []
        for index, images in seq.iter_frames():
            assert len(images) == 3
            assert [decode_frame(im) for im in images] == [(index, c) for c in range(3)]
            seen.append(index)
        assert seen == list(range(12))
        assert [i for i, _ in seq.iter_frames(start=4, stop=7)] == [4, 5, 6]


def test_random_access_read_frame(video_sequence_dir):
    with open_sequence(video_sequence_dir) as seq:
        for index in (11, 2, 7, 0, 0, 8):
            assert [decode_frame(im) for im in seq.read_frame(index)] == [(index, c) for c in range(3)]
        assert seq.frame_time(5) == pytest.approx(0.2)


def test_read_camera_reads_one_camera_and_checks_its_arguments(video_sequence_dir):
    from concurrent.futures import ThreadPoolExecutor

    with open_sequence(video_sequence_dir) as seq:
        for camera, index in ((2, 9), (0, 3), (2, 1), (1, 11)):
            assert decode_frame(seq.read_camera(camera, index)) == (index, camera)
        # One thread per camera, each seeking its own source.
        with ThreadPoolExecutor(3) as pool:
            got = list(pool.map(lambda c: [decode_frame(seq.read_camera(c, i)) for i in (10, 4, 7)], range(3)))
        assert got == [[(i, c) for i in (10, 4, 7)] for c in range(3)]
        with pytest.raises(SequenceError, match=r"camera index must be 0 … 2, got 3"):
            seq.read_camera(3, 0)
        with pytest.raises(SequenceError, match="outside"):
            seq.read_camera(0, 12)


def test_background_plates_lazy(video_sequence_dir):
    with open_sequence(video_sequence_dir) as seq:
        plates = seq.background_plates
        assert list(plates) == ["cam_01", "cam_02", "cam_03"]
        assert plates._cache == {}  # nothing read at open time
        assert decode_frame(plates["cam_01"]) == (0, 0)
        assert plates["cam_02"] is None
        assert decode_frame(plates["cam_03"]) == (0, 2)
        assert plates.path("cam_01").name == "cam01.png"


def test_image_sequence_and_sequence_toml(image_sequence_dir):
    with open_sequence(image_sequence_dir) as seq:
        assert seq.frame_rate == 30.0
        assert seq.info.up_axis == "+Z" and seq.info.notes == "synthetic"
        assert [decode_frame(im) for im in seq.read_frame(10)] == [(10, c) for c in range(3)]
        assert [i for i, _ in seq] == list(range(12))


def test_frame_rate_argument_is_last_resort(tmp_path, image_sequence_dir):
    root = build_sequence(tmp_path / "s", calib_names=("a",), media_names=("a",), n_frames=2, kind="images")
    with pytest.raises(SequenceError, match=r"frame rate is unknown.*add a line frame_rate = <fps> to .*\.toml"):
        open_sequence(root)
    with open_sequence(root, frame_rate=50) as seq:
        assert seq.frame_rate == 50.0
    with pytest.warns(SequenceWarning, match="frame_rate=50 is ignored.*30"):
        open_sequence(image_sequence_dir, frame_rate=50).close()
    with pytest.raises(SequenceError, match="positive"):
        open_sequence(root, frame_rate=-1)


def test_frames_selection(video_sequence_dir):
    with open_sequence(video_sequence_dir, frames=(3, 6)) as seq:
        assert seq.n_frames == 12 and len(seq) == 3
        assert [i for i, _ in seq.iter_frames()] == [3, 4, 5]
    with open_sequence(video_sequence_dir, frames=range(0, 12, 5)) as seq:
        assert [decode_frame(ims[1])[0] for _, ims in seq] == [0, 5, 10]


@pytest.mark.parametrize("frames", [(0, 13), (-1, 4), (5, 5)])
def test_frames_out_of_range(video_sequence_dir, frames):
    with pytest.raises(SequenceError, match=r"outside \[0, 12\).*12 frames"):
        open_sequence(video_sequence_dir, frames=frames)


def test_frame_index_out_of_range(video_sequence_dir):
    with open_sequence(video_sequence_dir) as seq:
        with pytest.raises(SequenceError, match=r"frame 12 is outside \[0, 12\)"):
            seq.read_frame(12)
        with pytest.raises(SequenceError, match=r"\[10, 14\) is outside \[0, 12\)"):
            list(seq.iter_frames(10, 14))


def test_missing_calibration(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir / "videos", root / "videos")
    with pytest.raises(SequenceError, match=r"no calibration\.toml"):
        open_sequence(root)
    with pytest.raises(SequenceError, match="does not exist"):
        open_sequence(tmp_path / "absent")


def test_bad_calibration_passes_calibration_error(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir, root)
    (root / "calibration.toml").write_text("[cam_01\nname = 1")
    with pytest.raises(CalibrationError, match=r"calibration\.toml"):
        open_sequence(root)


def test_missing_camera_video(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir, root)
    (root / "videos" / "cam02.mp4").unlink()
    with pytest.raises(SequenceError, match=r"no video or image folder for camera\(s\) cam_02\b"):
        open_sequence(root)
    shutil.rmtree(root / "videos")
    with pytest.raises(SequenceError, match="no camera media found"):
        open_sequence(root)


def test_names_that_do_not_match_are_not_guessed(tmp_path):
    root = build_sequence(tmp_path / "seq", media_names=("left", "middle", "right"), n_frames=2)
    with pytest.raises(SequenceError) as info:
        open_sequence(root)
    message = str(info.value)
    for name in ("cam_01", "cam_02", "cam_03", "left", "middle", "right", "rename"):
        assert name in message


def test_extra_media_warns(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir, root)
    write_video(root / "videos" / "cam09.mp4", 12, 0)
    (root / "background" / "cam77.png").write_bytes((root / "background" / "cam01.png").read_bytes())
    with pytest.warns(SequenceWarning) as record:
        open_sequence(root).close()
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert "cam09.mp4' has no camera in calibration.toml" in messages[0]
    assert "cam77.png: background plate matches no camera" in messages[1]


def test_different_frame_counts(tmp_path):
    root = build_sequence(tmp_path / "seq", n_frames=[12, 9, 12])
    # The fix the message suggests is a command-line option (not an argument of this function).
    with pytest.raises(SequenceError, match=r"cam_01: 12, cam_02: 9, cam_03: 12.*\(--frames 0:9\)"):
        open_sequence(root)
    with pytest.raises(SequenceError, match=r"--frames 0:9"):
        open_sequence(root, frames=(2, None))
    with pytest.warns(SequenceWarning, match="first 9 frames"):
        seq = open_sequence(root, frames=(2, 9))
    with seq:
        assert seq.n_frames == 9 and list(seq.frames) == list(range(2, 9))
    with pytest.warns(SequenceWarning, match="first 9 frames"):
        seq = open_sequence(root, truncate_to_shortest=True)
    with seq:
        assert seq.n_frames == 9
        assert [i for i, _ in seq] == list(range(9))
        with pytest.raises(SequenceError, match=r"outside \[0, 9\)"):
            seq.read_frame(10)


def test_truncated_video_in_sequence(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir, root)
    video = root / "videos" / "cam03.mp4"
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    with pytest.raises(SequenceError, match=r"cam03\.mp4.*truncated"):
        open_sequence(root)


def test_size_mismatch_warns_and_adopts_decoded_size(tmp_path):
    root = build_sequence(
        tmp_path / "seq",
        calib_sizes=[(72, 48), (64, 48), (64, 56)],
        principal_points=[(35.5, 23.5), (31.5, 23.5), (31.5, 27.5)],
        n_frames=2,
    )
    with pytest.warns(SequenceWarning) as record:
        seq = open_sequence(root)
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert "cam_01 decodes as 64x48 but the calibration says 72x48" in messages[0]
    assert "cam_03 decodes as 64x48 but the calibration says 64x56" in messages[1]
    with seq:
        assert [c.size for c in seq.cameras] == [(64, 48)] * 3
        np.testing.assert_array_equal(seq.cameras[0].K[:2, 2], [35.5, 23.5])


def test_size_mismatch_with_principal_point_outside_fails(tmp_path):
    root = build_sequence(
        tmp_path / "seq",
        calib_names=("c0",),
        media_names=("c0",),
        calib_sizes=[(160, 96)],
        principal_points=[(79.5, 47.5)],
        n_frames=2,
    )
    with pytest.raises(SequenceError, match=r"c0 decodes as 64x48.*160x96.*principal point \(79\.5, 47\.5\)"):
        open_sequence(root)


def test_bad_sequence_toml_key(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir, root)
    (root / "sequence.toml").write_text("frame_rate = 60\nfps = 60\n")
    with pytest.raises(SequenceError, match=r"sequence\.toml: unknown key\(s\) 'fps'.*frame_rate, up_axis"):
        open_sequence(root)


def test_video_and_images_for_one_camera_is_an_error(tmp_path, video_sequence_dir):
    root = tmp_path / "seq"
    shutil.copytree(video_sequence_dir, root)
    (root / "images" / "cam01").mkdir(parents=True)
    with pytest.raises(SequenceError, match="both a video"):
        open_sequence(root)


def test_streaming_keeps_memory_bounded(video_sequence_dir):
    """iter_frames is a generator: each step decodes one frame set, nothing is prefetched."""
    with open_sequence(video_sequence_dir) as seq:
        iterator = seq.iter_frames()
        index, images = next(iterator)
        assert index == 0 and len(images) == 3
        assert all(src._next == 1 for src in seq.sources)
        index, _ = next(iterator)
        assert index == 1 and all(src._next == 2 for src in seq.sources)


def test_paths_are_accepted_as_str(video_sequence_dir):
    with open_sequence(str(video_sequence_dir)) as seq:
        assert isinstance(seq.path, Path)


def test_other_video_containers_are_accepted(tmp_path):
    root = build_sequence(tmp_path / "seq", n_frames=5)
    (root / "videos" / "cam02.mp4").unlink()
    write_video(root / "videos" / "cam02.avi", 5, 1)
    with open_sequence(root) as seq:
        assert seq.sources[1].path.name == "cam02.avi"
        assert [decode_frame(im) for im in seq.read_frame(4)] == [(4, c) for c in range(3)]


def test_images_and_videos_can_be_mixed(tmp_path):
    root = build_sequence(tmp_path / "seq", n_frames=4)
    (root / "videos" / "cam03.mp4").unlink()
    write_image_folder(root / "images" / "cam03", 4, 2)
    with open_sequence(root) as seq:
        assert seq.frame_rate == pytest.approx(25.0)  # from the videos
        assert [decode_frame(im) for im in seq.read_frame(3)] == [(3, c) for c in range(3)]
