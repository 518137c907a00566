from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.errors import SequenceError
from mvpose.sequence.frame_source import (
    ImageFolderFrameSource,
    VideoFrameSource,
    natural_sort_key,
    open_frame_source,
)
from tests.sequence.synthetic import decode_frame, write_image_folder, write_video


def test_video_reports_container_metadata(video_file):
    with VideoFrameSource(video_file) as src:
        assert src.n_frames == len(src) == 12
        assert src.fps == pytest.approx(25.0)
        assert src.size == (64, 48)


def test_video_streams_frames_in_order(video_file):
    with VideoFrameSource(video_file) as src:
        frames = list(src)
        assert len(frames) == 12
        for i, image in enumerate(frames):
            assert image.dtype == np.uint8 and image.shape == (48, 64, 3)
            assert image.flags.c_contiguous
            assert decode_frame(image) == (i, 1)
        assert [i for i, _ in src.iter_frames(start=9)] == [9, 10, 11]


def test_video_random_access_matches_sequential(video_file):
    with VideoFrameSource(video_file) as src:
        sequential = [img.copy() for img in src]
    rng = np.random.default_rng(3)
    order = [*rng.permutation(12).tolist(), 11, 0, 5, 5, 6, 2]
    with VideoFrameSource(video_file) as src:
        for index in order:
            image = src.read(int(index))
            assert decode_frame(image)[0] == index
            np.testing.assert_array_equal(image, sequential[index])


def test_video_seek_fallback_reads_sequentially(video_file, monkeypatch):
    """When the container cannot seek, read() reopens and decodes up to the frame."""

    class NoSeek:
        def __init__(self):
            self.cap = cv2.VideoCapture(str(video_file))
            self.opened = 1

        def __getattr__(self, name):
            return getattr(self.cap, name)

        def set(self, prop, value):
            return False

    with VideoFrameSource(video_file) as src:
        src._cap.release()
        src._cap, src._next = NoSeek(), 0
        reopened = []
        monkeypatch.setattr(src, "_open", lambda: reopened.append(1) or NoSeek())
        for index in (10, 3, 11, 0):
            assert decode_frame(src.read(index))[0] == index
        assert len(reopened) == 2  # backwards jumps to 3 and 0 reopen; 10 and 11 go forward


def test_image_folder_natural_order(tmp_path):
    folder = write_image_folder(tmp_path / "cam", 12, 2)
    names = sorted(p.name for p in folder.iterdir())
    assert names[:3] == ["0.png", "1.png", "10.png"]  # lexical order is wrong
    with ImageFolderFrameSource(folder) as src:
        assert src.n_frames == 12 and src.fps is None and src.size == (64, 48)
        assert [decode_frame(img) for img in src] == [(i, 2) for i in range(12)]
        assert decode_frame(src.read(7)) == (7, 2)


def test_natural_sort_key():
    names = ["f10.png", "f2.png", "f1.jpg", "g0.png", "f02b.png"]
    assert sorted(names, key=natural_sort_key) == [
        "f1.jpg",
        "f2.png",
        "f02b.png",
        "f10.png",
        "g0.png",
    ]


def test_open_frame_source_dispatch(tmp_path, video_file):
    folder = write_image_folder(tmp_path / "cam", 2, 0)
    assert isinstance(open_frame_source(folder), ImageFolderFrameSource)
    with open_frame_source(video_file) as src:
        assert isinstance(src, VideoFrameSource)


@pytest.mark.parametrize("index", [-1, 12, 1.0])
def test_index_out_of_range(video_file, index):
    with VideoFrameSource(video_file) as src, pytest.raises(SequenceError, match=r"cam\.mp4"):
        src.read(index)


def test_missing_and_unreadable_video(tmp_path):
    with pytest.raises(SequenceError, match="does not exist"):
        VideoFrameSource(tmp_path / "nope.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"this is not a video" * 100)
    with pytest.raises(SequenceError, match=r"bad\.mp4.*ffmpeg"):
        VideoFrameSource(bad)


def test_truncated_video_raises_naming_file(tmp_path):
    """Decision: a truncated video raises SequenceError; we never report a shorter count.

    An mp4 cut in half loses its index (moov atom, written last), so it fails to open.
    """
    video = write_video(tmp_path / "cam01.mp4", 12, 0)
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    with pytest.raises(SequenceError, match=r"cam01\.mp4.*truncated.*ffmpeg"):
        VideoFrameSource(video)


def test_undecodable_frame_mid_stream(video_file):
    """A frame the container lists but the decoder cannot return -> error naming file and frame."""
    with VideoFrameSource(video_file) as src:
        real = src._cap

        class FailsAfterSix:
            def __init__(self):
                self.pos = src._next

            def read(self):
                if self.pos >= 6:
                    return False, None
                self.pos += 1
                return real.read()

            def __getattr__(self, name):
                return getattr(real, name)

        src._cap = FailsAfterSix()
        for i in range(6):
            src.read(i)
        with pytest.raises(SequenceError, match=r"cam\.mp4: cannot decode frame 6 of 12.*truncated"):
            src.read(6)
        src._cap = real


def test_image_folder_errors(tmp_path):
    with pytest.raises(SequenceError, match="does not exist"):
        ImageFolderFrameSource(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SequenceError, match=r"no \.png/\.jpg"):
        ImageFolderFrameSource(tmp_path / "empty")
    folder = write_image_folder(tmp_path / "cam", 3, 0)
    (folder / "1.png").write_bytes(b"garbage")
    with (
        ImageFolderFrameSource(folder) as src,
        pytest.raises(SequenceError, match=r"1\.png.*frame 1"),
    ):
        src.read(1)
    write_image_folder(tmp_path / "mixed", 2, 0)
    write_image_folder(tmp_path / "big", 1, 0, size=(32, 16))
    (tmp_path / "big" / "0.png").rename(tmp_path / "mixed" / "2.png")
    with (
        ImageFolderFrameSource(tmp_path / "mixed") as src,
        pytest.raises(SequenceError, match="one size"),
    ):
        src.read(2)


def test_closed_source_raises(video_file):
    src = VideoFrameSource(video_file)
    src.close()
    src.close()
    with pytest.raises(SequenceError, match="closed"):
        src.read(0)
