import pytest

from mvpose.motion.bvh import BvhError
from mvpose.motion.takes import BENCHMARK_STYLES, list_takes, parse_take_name, split_takes
from tests.motion.conftest import SHARED_BVH, needs_shared


def test_split_by_style(tmp_path):
    names = [
        "dataset-1_bow_normal_001.bvh", "dataset-1_bow_happy_001.bvh",
        "dataset-2_walk-turn-left_elderly_002.bvh", "dataset-2_wave-left-hand_youthful_001.BVH",
        "odd.bvh",
    ]  # fmt: skip
    for n in names:
        (tmp_path / n).write_text("x")
    (tmp_path / "notes.txt").write_text("x")
    assert [p.name for p in list_takes(tmp_path)] == sorted(names)
    bench, train = split_takes(tmp_path)
    assert [p.name for p in bench] == [
        "dataset-1_bow_normal_001.bvh",
        "dataset-2_walk-turn-left_elderly_002.bvh",
    ]
    assert {p.name for p in train} == set(names) - {p.name for p in bench}
    assert parse_take_name(tmp_path / names[2]).motion == "walk-turn-left"


def test_errors(tmp_path):
    with pytest.raises(BvhError, match="not found"):
        list_takes(tmp_path / "missing")
    with pytest.raises(BvhError, match=r"no \.bvh files"):
        split_takes(tmp_path)


@needs_shared
@pytest.mark.shared_data
def test_shared_split():
    bench, train = split_takes(SHARED_BVH)
    assert (len(bench), len(train)) == (70, 77)
    assert not set(bench) & set(train)
    assert all(parse_take_name(p).style in BENCHMARK_STYLES for p in bench)
    assert split_takes(SHARED_BVH) == (bench, train)
