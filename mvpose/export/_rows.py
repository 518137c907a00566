"""Pick one person's rows of a pose table, one per frame, over its frame range."""

from __future__ import annotations

import numpy as np

from mvpose.sequence.pose_table import MISSING_INT, PoseTable


def person_rows(table: PoseTable, has_data: np.ndarray, person: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(frames, rows): every frame from the table's first to its last, and the row of ``person`` there (-1: none).

    ``has_data`` (N,) marks rows that hold an estimate.  With ``person=None``
    the rows with data must all belong to one person.  Raises ValueError
    when the table is empty, holds several persons and ``person`` is None,
    or has two rows with data for one frame.
    """
    if len(table) == 0:
        raise ValueError("the pose table is empty: nothing to export")
    persons = sorted({int(p) for p, d in zip(table.person, has_data, strict=True) if d and p != MISSING_INT})
    if person is None:
        if len(persons) > 1:
            raise ValueError(f"the pose table holds persons {persons}; this export holds one: pass person= one of them")
        keep = has_data
    else:
        keep = has_data & ((table.person == person) | (table.person == MISSING_INT))
    f0, f1 = int(table.frame.min()), int(table.frame.max())
    frames = np.arange(f0, f1 + 1)
    rows = np.full(frames.shape, -1, dtype=np.int64)
    for i in np.flatnonzero(keep):
        k = int(table.frame[i]) - f0
        if rows[k] >= 0:
            raise ValueError(f"frame {int(table.frame[i])} has several estimates for one person; keep one per frame")
        rows[k] = i
    return frames, rows
