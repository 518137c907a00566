from __future__ import annotations

from mvpose.sequence.camera_names import match_camera_names, normalise_camera_name


def test_normalise():
    assert normalise_camera_name("Cam_01") == "cam01"
    assert normalise_camera_name("cam-01 (left)") == "cam01left"


def test_exact_match_wins_over_normalised():
    m = match_camera_names(["cam01", "cam_01"], ["cam_01", "cam01"])
    assert m.pairs == {"cam01": "cam01", "cam_01": "cam_01"}
    assert m.missing == m.extra == m.ambiguous == ()


def test_normalised_match_and_leftovers():
    m = match_camera_names(["cam_01", "cam_02", "side"], ["CAM01", "cam02", "extra"])
    assert m.pairs == {"cam_01": "CAM01", "cam_02": "cam02"}
    assert m.missing == ("side",) and m.extra == ("extra",) and m.ambiguous == ()


def test_no_guessing_by_order():
    m = match_camera_names(["cam_01", "cam_02"], ["a", "b"])
    assert m.pairs == {} and m.missing == ("cam_01", "cam_02") and m.extra == ("a", "b")


def test_ambiguous_normalised_names():
    m = match_camera_names(["cam_01"], ["cam-01", "CAM01"])
    assert m.pairs == {} and m.ambiguous == ("cam_01",) and m.missing == ("cam_01",)
    m = match_camera_names(["cam_01", "cam-01"], ["cam01"])
    assert m.pairs == {} and m.ambiguous == ("cam_01", "cam-01")
