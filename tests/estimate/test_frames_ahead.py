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


@pytest.mark.parametrize("ahead", [True, False])
def test_a_second_stage_sees_every_prepared_frame_in_order_on_its_own_thread(ahead):
    log = []

    def prepare(f, images):
        log.append(("prepare", f, threading.current_thread().name))
        return f"features {f}"

    def then(f, prepared):
        log.append(("then", f, threading.current_thread().name))
        return f"detections of {prepared}"

    with FramesAhead(_frames(6, log), prepare, lambda f: f != 3, then=then, ahead=ahead) as frames:
        got = list(frames)
    assert got == [(f, f"images {f}", None if f == 3 else f"detections of features {f}") for f in range(6)]
    assert [f for kind, f, _ in log if kind == "then"] == [0, 1, 2, 4, 5]
    threads = {kind: {name for k, _, name in log if k == kind} for kind in ("decode", "prepare", "then")}
    if ahead:
        assert threads["decode"] == threads["prepare"] and len(threads["prepare"]) == 1
        assert len(threads["then"]) == 1 and threads["then"].isdisjoint(threads["prepare"])
        assert threading.current_thread().name not in threads["then"] | threads["prepare"]
    else:
        assert threads["decode"] | threads["prepare"] | threads["then"] == {threading.current_thread().name}


def test_with_a_second_stage_the_first_runs_two_frames_ahead():
    prepared_2 = threading.Event()

    def prepare(f, images):
        if f == 2:
            prepared_2.set()
        return f

    with FramesAhead(_frames(4, []), prepare, lambda f: True, then=lambda f, x: x) as frames:
        it = iter(frames)
        assert next(it)[0] == 0
        # While the caller holds frame 0, frame 1 is in the second stage and frame 2 in the first.
        assert prepared_2.wait(timeout=10.0)
        assert [item[0] for item in it] == [1, 2, 3]


@pytest.mark.parametrize("fail_in", ["decode", "prepare", "then"])
def test_an_error_in_either_stage_comes_with_its_frame(fail_in):
    got = []

    def prepare(f, images):
        if fail_in == "prepare" and f == 2:
            raise ValueError("frame 2 failed")
        return f

    def then(f, x):
        if fail_in == "then" and f == 2:
            raise ValueError("frame 2 failed")
        return x

    frames_in = _frames(6, [], fail_at=2 if fail_in == "decode" else None)
    with pytest.raises(ValueError, match="frame 2"):
        with FramesAhead(frames_in, prepare, lambda f: True, then=then) as frames:
            for f, _, _ in frames:
                got.append(f)
    assert got == [0, 1]


def test_leaving_early_with_a_second_stage_waits_for_both_stages():
    busy = []
    done = []
    release = threading.Event()

    def then(f, x):
        busy.append(f)
        release.wait(0.2)
        done.append(f)
        return x

    with FramesAhead(_frames(8, []), lambda f, im: f, lambda f: True, then=then) as frames:
        for _ in frames:
            break
    # Everything that started has finished when the context closes, and nothing starts afterwards.
    assert busy == done
    settled = list(done)
    threading.Event().wait(0.3)
    assert done == settled and len(done) <= 3
