"""Reading and writing BVH motion-capture files, and their forward kinematics.

A BVH file has a HIERARCHY (``ROOT``/``JOINT`` blocks nested with braces,
each with an ``OFFSET`` and a ``CHANNELS`` line, leaves ``End Site`` with an
``OFFSET`` only) and a MOTION section (``Frames:``, ``Frame Time:``, then one
row of channel values per frame, in the order the channels appear in the
hierarchy).

Conventions used here (those of the format, as Biovision and most exporters
write it):

* Rotation channels are in degrees and compose *intrinsically* in the order
  listed: ``Zrotation Xrotation Yrotation`` means ``R_local = Rz(z) Rx(x) Ry(y)``.
  Any subset and order of the six channels is read.
* A joint's local translation is its ``OFFSET``; a position channel present
  on a joint (root or not) *replaces* the matching component of the OFFSET.
  World transform: ``T_j = T_parent · Trans(t_j) · R_j``.
* End Sites are kept as joints without channels, named ``<parent>_End`` and
  flagged in :attr:`BvhClip.end_site`.

The Bandai Namco motion-capture takes (Bandai Namco Research Motiondataset) give
every joint six channels.  Their ``joint_Root`` stays at the origin; the
``Hips`` position channels carry the body's translation (its OFFSET, e.g.
``0.8 94.0 -452.2``, is a stale rest position and is NOT added); for every
other joint the position channels equal the OFFSET up to rounding noise
(at most 1e-5 cm over all 147 takes), so reading them as replacements and adding
them to the offset would double the bone lengths.  Units are whatever the
file uses (centimetres, Y up for those takes); see
:mod:`mvpose.motion.retarget` for the conversion to the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.errors import MvposeError

CHANNEL_NAMES: tuple[str, ...] = (
    "Xposition",
    "Yposition",
    "Zposition",
    "Xrotation",
    "Yrotation",
    "Zrotation",
)


class BvhError(MvposeError, ValueError):
    """A BVH file is missing or malformed (the message names file and line)."""


@dataclass(frozen=True, eq=False)
class BvhClip:
    """One BVH take.

    joint_names : (J,) names, parents before children (file order).
    parents : (J,) int64 parent index, -1 for a root.
    offsets : (J, 3) float64 OFFSET of each joint in its parent's frame (file units).
    channels : per joint, the channel names in file order (empty for End Sites).
    channel_start : (J,) int64 first column of each joint's channels in ``motion``.
    end_site : (J,) bool, True for End Sites.
    frame_time : seconds per frame.
    motion : (F, C) float64 channel values (file units, rotations in degrees).
    source : the file it was read from (for messages and provenance).
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: np.ndarray
    end_site: np.ndarray
    frame_time: float
    motion: np.ndarray
    source: str = "<memory>"

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def frame_rate(self) -> float:
        """Frames per second (1 / frame_time)."""
        return 1.0 / self.frame_time

    def joint_index(self, name: str) -> int:
        """Index of a joint by name; a BvhError names the file and the known joints."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise BvhError(
                f"{self.source}: no joint named {name!r}; joints are {', '.join(self.joint_names)}"
            ) from None

    def _frame_rows(self, frames) -> np.ndarray:
        if frames is None:
            return self.motion
        idx = np.atleast_1d(np.asarray(frames))
        if idx.dtype.kind not in "iu" or idx.ndim != 1:
            raise ValueError("frames must be None, an integer or a 1-D sequence of integers")
        if idx.size and (idx.min() < -self.n_frames or idx.max() >= self.n_frames):
            raise ValueError(f"frame index out of range for {self.n_frames} frames ({self.source})")
        return self.motion[idx]

    def world_transforms(self, frames=None) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) of every joint (file units).

        Vectorised over frames: one pass over the joints in file order, each
        a batched matrix product ``R_j = R_parent R_local``,
        ``p_j = p_parent + R_parent t_local``.
        """
        rows = self._frame_rows(frames)
        n = rows.shape[0]
        rot = np.empty((n, self.n_joints, 3, 3))
        pos = np.empty((n, self.n_joints, 3))
        for j in range(self.n_joints):
            t = np.broadcast_to(self.offsets[j], (n, 3)).copy()
            r_local = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
            start = int(self.channel_start[j])
            for k, ch in enumerate(self.channels[j]):
                col = rows[:, start + k]
                axis = "XYZ".index(ch[0])
                if ch.endswith("position"):
                    t[:, axis] = col
                else:
                    r_local = r_local @ elementary_rotations(axis, np.radians(col))
            p = self.parents[j]
            if p < 0:
                rot[:, j] = r_local
                pos[:, j] = t
            else:
                rot[:, j] = rot[:, p] @ r_local
                pos[:, j] = pos[:, p] + np.einsum("fik,fk->fi", rot[:, p], t)
        return rot, pos

    def world_positions(self, frames=None) -> np.ndarray:
        """(F, J, 3) world joint positions (file units)."""
        return self.world_transforms(frames)[1]

    def world_rotations(self, frames=None) -> np.ndarray:
        """(F, J, 3, 3) world joint rotations (joint frame -> BVH world)."""
        return self.world_transforms(frames)[0]


def elementary_rotations(axis: int, angles: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations by ``angles`` (N,) radians about x (0), y (1) or z (2)."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((angles.shape[0], 3, 3))
    i, k = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, k, k] = c
    out[:, i, k] = -s
    out[:, k, i] = s
    return out


class _Lines:
    """Token stream over the HIERARCHY lines, keeping line numbers for errors."""

    def __init__(self, lines: list[str], source: str):
        self.lines = lines
        self.i = 0
        self.source = source

    def next(self) -> tuple[int, list[str]]:
        while self.i < len(self.lines):
            self.i += 1
            tok = self.lines[self.i - 1].split()
            if tok:
                return self.i, tok
        raise BvhError(f"{self.source}: unexpected end of file inside HIERARCHY")

    def fail(self, line: int, msg: str):
        raise BvhError(f"{self.source}, line {line}: {msg}")


def _floats(tokens: list[str], n: int, lines: _Lines, line: int, what: str) -> list[float]:
    if len(tokens) != n:
        lines.fail(line, f"{what} needs {n} numbers, got {len(tokens)}")
    try:
        return [float(t) for t in tokens]
    except ValueError:
        lines.fail(line, f"{what}: not a number in {' '.join(tokens)!r}")
    return []  # unreachable


def _parse_joint(lines: _Lines, name: str, parent: int, out: dict, is_end: bool) -> None:
    line, tok = lines.next()
    if tok != ["{"]:
        lines.fail(line, f"expected '{{' after joint {name!r}, got {' '.join(tok)!r}")
    line, tok = lines.next()
    if tok[0] != "OFFSET":
        lines.fail(line, f"expected OFFSET in joint {name!r}, got {tok[0]!r}")
    offset = _floats(tok[1:], 3, lines, line, "OFFSET")
    index = len(out["names"])
    out["names"].append(name)
    out["parents"].append(parent)
    out["offsets"].append(offset)
    out["end"].append(is_end)
    chans: tuple[str, ...] = ()
    line, tok = lines.next()
    if not is_end:
        if tok[0] != "CHANNELS":
            lines.fail(line, f"expected CHANNELS in joint {name!r}, got {tok[0]!r}")
        try:
            n = int(tok[1])
        except (IndexError, ValueError):
            lines.fail(line, "CHANNELS must be followed by a channel count")
        chans = tuple(tok[2:])
        if len(chans) != n:
            lines.fail(line, f"CHANNELS says {n} channels but lists {len(chans)}")
        bad = [c for c in chans if c not in CHANNEL_NAMES]
        if bad or len(set(chans)) != len(chans):
            lines.fail(line, f"bad or repeated channel names {chans}; allowed: {CHANNEL_NAMES}")
        line, tok = lines.next()
    out["channels"].append(chans)
    while tok != ["}"]:
        if is_end:
            lines.fail(line, f"an End Site holds only an OFFSET, got {' '.join(tok)!r}")
        if tok[0] == "JOINT" and len(tok) == 2:
            _parse_joint(lines, tok[1], index, out, False)
        elif tok[:2] == ["End", "Site"]:
            _parse_joint(lines, f"{name}_End", index, out, True)
        else:
            lines.fail(line, f"expected JOINT, End Site or '}}' in joint {name!r}, got {tok!r}")
        line, tok = lines.next()


def parse_bvh(text: str, source: str = "<string>") -> BvhClip:
    """Parse BVH text; errors name ``source`` and the line."""
    all_lines = text.splitlines()
    motion_at = next((i for i, s in enumerate(all_lines) if s.strip() == "MOTION"), None)
    if motion_at is None:
        raise BvhError(f"{source}: no MOTION section (is this a BVH file?)")
    lines = _Lines(all_lines[:motion_at], source)
    line, tok = lines.next()
    if tok != ["HIERARCHY"]:
        lines.fail(line, f"a BVH file starts with HIERARCHY, got {' '.join(tok)!r}")
    out: dict = {"names": [], "parents": [], "offsets": [], "channels": [], "end": []}
    while lines.i < len(lines.lines) and any(s.strip() for s in lines.lines[lines.i :]):
        line, tok = lines.next()
        if tok[0] != "ROOT" or len(tok) != 2:
            lines.fail(line, f"expected 'ROOT <name>', got {' '.join(tok)!r}")
        _parse_joint(lines, tok[1], -1, out, False)
    if not out["names"]:
        raise BvhError(f"{source}: HIERARCHY has no ROOT joint")
    if len(set(out["names"])) != len(out["names"]):
        raise BvhError(f"{source}: joint names are not unique")
    counts = [len(c) for c in out["channels"]]
    n_channels = int(sum(counts))

    rows = [(i + 1, s) for i, s in enumerate(all_lines[motion_at + 1 :], start=motion_at) if s.strip()]
    if len(rows) < 2 or not rows[0][1].strip().startswith("Frames:"):
        raise BvhError(f"{source}, line {motion_at + 2}: expected 'Frames: <n>' after MOTION")
    try:
        n_frames = int(rows[0][1].split(":", 1)[1])
    except ValueError:
        raise BvhError(f"{source}, line {rows[0][0]}: bad frame count {rows[0][1]!r}") from None
    ft = rows[1][1].strip()
    try:
        if not ft.startswith("Frame Time:"):
            raise ValueError
        frame_time = float(ft.split(":", 1)[1])
    except ValueError:
        raise BvhError(f"{source}, line {rows[1][0]}: expected 'Frame Time: <seconds>'") from None
    if not frame_time > 0:
        raise BvhError(f"{source}, line {rows[1][0]}: Frame Time must be > 0, got {frame_time}")
    data = rows[2:]
    if len(data) < n_frames:
        raise BvhError(
            f"{source}: truncated motion: 'Frames: {n_frames}' but only {len(data)} rows of "
            "channel values; re-export the take or fix the frame count"
        )
    if len(data) > n_frames:
        raise BvhError(f"{source}, line {data[n_frames][0]}: more motion rows than 'Frames: {n_frames}'")
    tokens: list[str] = []
    for line_no, s in data:
        vals = s.split()
        if len(vals) != n_channels:
            raise BvhError(
                f"{source}, line {line_no}: motion row has {len(vals)} values, the hierarchy "
                f"declares {n_channels} channels"
            )
        tokens.extend(vals)
    try:
        motion = np.array(tokens, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        for line_no, s in data:
            try:
                [float(v) for v in s.split()]
            except ValueError:
                raise BvhError(f"{source}, line {line_no}: motion row is not numeric") from None
        raise
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    return BvhClip(
        joint_names=tuple(out["names"]),
        parents=np.array(out["parents"], dtype=np.int64),
        offsets=np.array(out["offsets"], dtype=np.float64).reshape(-1, 3),
        channels=tuple(out["channels"]),
        channel_start=starts,
        end_site=np.array(out["end"], dtype=np.bool_),
        frame_time=frame_time,
        motion=motion,
        source=source,
    )


def read_bvh(path: str | Path) -> BvhClip:
    """Read a BVH file (see the module docstring for the conventions)."""
    path = Path(path)
    if not path.is_file():
        raise BvhError(f"BVH file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise BvhError(f"cannot read BVH file {path}: {exc}") from None
    return parse_bvh(text, str(path))


def format_bvh(clip: BvhClip) -> str:
    """BVH text of a clip; floats written with ``repr`` so reading it back is exact.

    The joints must be in depth-first file order (as :func:`parse_bvh` returns
    them), so that the motion columns follow the hierarchy.
    """
    out = ["HIERARCHY"]
    children: dict[int, list[int]] = {}
    for j, p in enumerate(clip.parents):
        children.setdefault(int(p), []).append(j)

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        if clip.end_site[j]:
            out.append(f"{ind}End Site")
        else:
            out.append(f"{ind}{'ROOT' if clip.parents[j] < 0 else 'JOINT'} {clip.joint_names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET " + " ".join(repr(float(v)) for v in clip.offsets[j]))
        if not clip.end_site[j]:
            ch = clip.channels[j]
            out.append(f"{ind}  CHANNELS {len(ch)} " + " ".join(ch))
        for c in children.get(j, []):
            emit(c, depth + 1)
        out.append(f"{ind}}}")

    for r in children.get(-1, []):
        emit(r, 0)
    out += ["MOTION", f"Frames: {clip.n_frames}", f"Frame Time: {clip.frame_time!r}"]
    out += [" ".join(repr(float(v)) for v in row) for row in clip.motion]
    return "\n".join(out) + "\n"


def write_bvh(clip: BvhClip, path: str | Path) -> Path:
    """Write a clip as a BVH file (round-trips exactly through :func:`read_bvh`)."""
    path = Path(path)
    path.write_text(format_bvh(clip), encoding="utf-8")
    return path
