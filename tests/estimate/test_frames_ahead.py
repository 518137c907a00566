import threading

import pytest

from mvpose.estimate.frames_ahead import FramesAhead


def _frames(n, log, fail_at=None):
    for f in range(n):
        if f == fail_at:
            raise ValueError(f"frame {f} is truncated")
        log.append(("decode", f, threading.current_thread().name))
        yield f, f"images {f}"


@pytest.mark.parametrize("ahead", [True, False])
def test_same_frames_in_order_and_only_the_wanted_ones_prepared(ahead):
    log = []

    def prepare(f, images):
        log.append(("prepare", f, threading.current_thread().name))
        return f"features of {images}"

    with FramesAhead(_frames(6, log), prepare, lambda f: f >= 2, ahead=ahead) as frames:
        got = list(frames)
    assert got == [(f, f"images {f}", f"features of images {f}" if f >= 2 else None) for f in range(6)]
    assert [f for kind, f, _ in log if kind == "prepare"] == [2, 3, 4, 5]
    assert [f for kind, f, _ in log if kind == "decode"] == list(range(6))
    helper = {name for _, _, name in log}
    if ahead:
        assert helper and all(name.startswith("mvpose-ahead") for name in helper)
    else:
        assert helper == {threading.current_thread().name}


def test_the_next_frame_is_prepared_while_the_caller_works_on_this_one():
    started = threading.Event()

    def prepare(f, images):
        if f == 1:
            started.set()
        return f

    with FramesAhead(_frames(3, []), prepare, lambda f: True) as frames:
        it = iter(frames)
        assert next(it)[0] == 0
        # Frame 1 is under way before the caller asks for it.
        assert started.wait(timeout=10.0)
        assert [item[0] for item in it] == [1, 2]


def test_an_error_comes_with_the_frame_that_caused_it():
    got = []
    with pytest.raises(ValueError, match="frame 3 is truncated"):
        with FramesAhead(_frames(6, [], fail_at=3), lambda f, im: f, lambda f: True) as frames:
            for f, _, _ in frames:
                got.append(f)
    assert got == [0, 1, 2]


def test_leaving_early_waits_for_the_frame_in_flight():
    finished = []
    running = threading.Event()
    decoded = []

    def prepare(f, images):
        if f == 1:
            running.set()
            threading.Event().wait(0.2)  # still busy when the caller leaves
        finished.append(f)
        return f

    with FramesAhead(_frames(5, decoded), prepare, lambda f: True) as frames:
        for _ in frames:
            assert running.wait(timeout=10.0)
            break
    # Frame 1 was in flight when the loop left: it finished before the context closed, and nothing came after.
    assert finished == [0, 1]
    threading.Event().wait(0.1)
    assert finished == [0, 1] and [f for _, f, _ in decoded] == [0, 1]
