"""Listing BVH takes and splitting them into benchmark and training sets, by style.

Takes are named ``dataset-N_<motion>_<style>_<take>.bvh`` (Bandai Namco
Research Motion Dataset).  The split keeps the takes that animate benchmark
sequences apart from those that train the motion model of §3.7 (the paper
kept its test subjects out of its training data): a take goes to the
benchmark when its style is in :data:`BENCHMARK_STYLES`, else to training.
On the shared takes both sides hold bows, waves (one and both hands),
raised hands, guiding gestures and walks with turns; the few takes that
exist only in the normal style (plain walk, call, punch, slash, respond)
are all on the benchmark side.

Benchmark styles: normal, active, elderly / old, exhausted / tired (everyday
movement at varied speeds: 70 of the 147 shared takes).  Training styles:
all others (feminine, masculine/masculinity, youthful, childish, angry,
happy, sad, proud, giant, musical, chimpira, not-confident: 77 takes).
A file whose name does not follow the pattern is a training take (style
``""``), so the benchmark side only ever holds recognised takes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mvpose.motion.bvh import BvhError

BENCHMARK_STYLES: frozenset[str] = frozenset({"normal", "active", "elderly", "old", "exhausted", "tired"})


@dataclass(frozen=True)
class TakeName:
    """The parts of a take's file name (empty strings when it has another pattern)."""

    path: Path
    dataset: str
    motion: str
    style: str
    take: str


def parse_take_name(path: str | Path) -> TakeName:
    """Split ``dataset-N_<motion>_<style>_<take>.bvh`` into its parts."""
    path = Path(path)
    parts = path.stem.split("_")
    if len(parts) == 4 and parts[0].startswith("dataset-"):
        return TakeName(path, parts[0], parts[1], parts[2], parts[3])
    return TakeName(path, "", "", "", "")


def list_takes(bvh_dir: str | Path) -> list[Path]:
    """Sorted ``*.bvh`` files (case-insensitive suffix) directly in ``bvh_dir``."""
    d = Path(bvh_dir)
    if not d.is_dir():
        raise BvhError(f"BVH folder not found: {d} (pass the folder that holds the .bvh takes)")
    takes = sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() == ".bvh")
    if not takes:
        raise BvhError(f"no .bvh files in {d}")
    return takes


def split_takes(bvh_dir: str | Path) -> tuple[list[Path], list[Path]]:
    """(benchmark_takes, training_takes), each sorted; disjoint and deterministic (by style)."""
    bench, train = [], []
    for p in list_takes(bvh_dir):
        (bench if parse_take_name(p).style in BENCHMARK_STYLES else train).append(p)
    return bench, train
