"""Match the camera names of a calibration to the names of media files.

Rule (docs/contracts.md, "Sequence folder"): an exact name match first; else a match
after normalising both names (lower-case, non-alphanumerics dropped, so
``cam_01`` == ``cam01``); nothing else.  Names that still do not match are
never paired by position or sort order: the caller reports them.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass


def normalise_camera_name(name: str) -> str:
    """Lower-case ``name`` and drop every non-alphanumeric character."""
    return re.sub(r"[^0-9a-z]", "", name.lower())


@dataclass(frozen=True)
class CameraNameMatch:
    """Result of :func:`match_camera_names`.

    ``pairs`` maps calibration name -> media name; ``missing`` are calibration
    names without media, ``extra`` media names without a calibration entry,
    ``ambiguous`` calibration names whose normalised form fits several media.
    """

    pairs: dict[str, str]
    missing: tuple[str, ...]
    extra: tuple[str, ...]
    ambiguous: tuple[str, ...]


def match_camera_names(calibration_names: Sequence[str], media_names: Sequence[str]) -> CameraNameMatch:
    """Pair calibration camera names with media names (exact, then normalised)."""
    media_left = list(media_names)
    pairs: dict[str, str] = {}
    for name in calibration_names:
        if name in media_left:
            pairs[name] = name
            media_left.remove(name)
    ambiguous: list[str] = []
    for name in calibration_names:
        if name in pairs:
            continue
        key = normalise_camera_name(name)
        hits = [m for m in media_left if normalise_camera_name(m) == key]
        rivals = [c for c in calibration_names if c not in pairs and normalise_camera_name(c) == key]
        if len(hits) == 1 and len(rivals) == 1:
            pairs[name] = hits[0]
            media_left.remove(hits[0])
        elif hits:
            ambiguous.append(name)
    missing = tuple(n for n in calibration_names if n not in pairs)
    return CameraNameMatch(
        pairs={n: pairs[n] for n in calibration_names if n in pairs},
        missing=missing,
        extra=tuple(media_left),
        ambiguous=tuple(ambiguous),
    )
