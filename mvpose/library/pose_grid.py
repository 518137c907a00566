"""The set H of allowable 3D poses (§3.4.1, Appendix A.3, Table 5 and inequalities 21).

Factorised representation.  A grid pose is a torso combo t = (φt, θt, ψt), a
head combo h = (φh, ψh), a left-arm combo l and a right-arm combo r =
(φs, θs, ψs, θe).  Torso and head combos are the full products of their
value tables; arm combos are those of the product that pass the inequalities
(21) (and the optional straight-arm de-duplication).  Collisions
(:func:`collision_pairs`) are decided per part pair in the torso frame and
split by what they depend on (the arms hang from the torso frame, so no pair
depends on the torso angles):

* arm vs torso, neck, own hand: the arm combo only;
* arm vs head: the arm combo and the head combo;
* left arm vs right arm: the two arm combos.

So H = torso combos x {(h, l, r) allowed}, stored as one sorted array of
pair keys ``l * A + r`` per head combo (``pair_key``, segments
``head_offset``).  Pose index n = t * P + p with P = ``len(pair_key)``;
nothing is stored per pose.  Angles are radians in code, degrees in files.
See ``docs/pose_grid.md`` for the counts and the reading of Table 5.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np

from mvpose.body.body_model import PARENT, BodyModel
from mvpose.body.collision import collision_samples, non_adjacent_pairs, pairs_collide
from mvpose.body.kinematics import forward_kinematics
from mvpose.config.schema import from_table, to_table
from mvpose.errors import ConfigError, LibraryError
from mvpose.library import _pose_grid_kernels as _k
from mvpose.library.library_config import AngleRange, PoseGridConfig

#: Config fields of the nine angle rows of Table 5, in eq. 3 order (arms shared by both sides).
ANGLE_ROWS: tuple[str, ...] = ("phi_t", "theta_t", "psi_t", "phi_h", "psi_h", "phi_s", "theta_s", "psi_s", "theta_e")
#: Neutral value (degrees) of the rows that ``reading = "neutral_torso_head"`` fixes
#: (``"neutral_head"`` fixes the head rows only and crosses the torso lean rows).
NEUTRAL_DEG = {"phi_t": 90.0, "theta_t": 90.0, "phi_h": 0.0, "psi_h": 0.0}
#: Pairs never tested: parent-child (``non_adjacent_pairs``) and neck-head (joined at the head pivot).
EXCLUDED_PAIRS: tuple[tuple[int, int], ...] = ((1, 2),)
_TWO_PI = 2.0 * np.pi
_ATOL = 1e-9


def collision_pairs() -> np.ndarray:
    """(K, 2) part pairs whose collision rejects a pose (the full-body set; see module doc)."""
    return non_adjacent_pairs(PARENT, exclude=EXCLUDED_PAIRS)


def _split_pairs(pairs: np.ndarray) -> dict[str, np.ndarray]:
    """Split the pair set by what the pair depends on: body/head pairs per side, left-right pairs."""
    side = {3: "l", 4: "l", 5: "l", 6: "r", 7: "r", 8: "r"}
    out: dict[str, list] = {"l_body": [], "l_head": [], "r_body": [], "r_head": [], "lr": []}
    for a, b in pairs.tolist():
        sa, sb = side.get(a), side.get(b)
        if sa and sb:
            out["lr" if sa != sb else f"{sa}_body"].append((a, b) if sa != "r" or sa == sb else (b, a))
        elif sa or sb:
            other = b if sa else a
            out[f"{sa or sb}_head" if other == 2 else f"{sa or sb}_body"].append((a, b))
        else:  # torso/neck/head among themselves: would make torso/head combos collide
            raise ConfigError(f"collision pair {(a, b)} within torso/neck/head is not supported by the pose grid")
    return {k: np.array(v, dtype=np.int64).reshape(-1, 2) for k, v in out.items()}


def angle_values(r: AngleRange) -> np.ndarray:
    """(steps,) radians: ``steps`` values evenly spaced over [low, high] (Table 5 row), [low] if steps == 1."""
    if r.steps == 1:
        return np.radians(np.array([r.low]))
    return np.radians(np.linspace(r.low, r.high, r.steps))


def inequalities_21(phi_s, theta_s, psi_s, theta_e) -> np.ndarray:
    """Appendix A.3, eq. 21 (degrees in, bool out): θs ≤ 1.5θe + 310; θs ≤ −0.5ψs + 110 if ψs > 40; φs ≥ 3ψs − 160."""
    phi_s, theta_s, psi_s, theta_e = (np.asarray(x, dtype=np.float64) for x in (phi_s, theta_s, psi_s, theta_e))
    ok = theta_s <= 1.5 * theta_e + 310.0 + _ATOL
    ok &= ~((psi_s > 40.0) & (theta_s > -0.5 * psi_s + 110.0 + _ATOL))
    ok &= phi_s >= 3.0 * psi_s - 160.0 - _ATOL
    return ok


def _is_circle(v: np.ndarray) -> bool:
    """True when the ψt table is uniform and covers the full circle (so index shifts wrap)."""
    if v.size < 2:
        return False
    d = np.diff(v)
    return bool(np.allclose(d, d[0], atol=1e-9) and abs(v.size * d[0] - _TWO_PI) < 1e-9)


def _snap(values: np.ndarray, x: np.ndarray, circular: bool) -> np.ndarray:
    """Index of the nearest table value per x (radians), the first on ties; circular distance when ``circular``."""
    out = np.empty(x.shape[0], dtype=np.int64)
    _k.snap_kernel(np.ascontiguousarray(values, np.float64), np.ascontiguousarray(x, np.float64), bool(circular), out)
    return out


@dataclass(frozen=True, eq=False)
class PoseGrid:
    """The allowable pose set H (§3.4.1), factorised; see the module docstring.

    values : nine (n_k,) float64 tables (radians) in ``ANGLE_ROWS`` order.
    arm_codes : (A, 4) uint8 value indices (φs, θs, ψs, θe) of the allowed arm combos.
    pair_key : (P,) uint32/uint64 ``l * A + r`` of allowed arm pairs, sorted within each head segment.
    head_offset : (H + 1,) int64 segment bounds of head combo h = iφh * n_ψh + iψh in ``pair_key``.
    config : the grid configuration; body_fingerprint : the body model's fingerprint;
    stats : counts (and seconds) per filtering step; coarse_factor : 1 for a built grid.
    """

    values: tuple[np.ndarray, ...]
    arm_codes: np.ndarray
    pair_key: np.ndarray
    head_offset: np.ndarray
    config: PoseGridConfig
    body_fingerprint: str
    stats: dict = field(default_factory=dict)
    coarse_factor: int = 1
    _row_ptr: np.ndarray = field(init=False, repr=False)
    _arm_lut: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n_arm, n_head = self.n_arm, self.n_head
        if self.head_offset.shape != (n_head + 1,) or self.head_offset[-1] != self.pair_key.size:
            raise LibraryError("pose grid: head_offset does not match the head tables and pair_key; rebuild the grid")
        left = (self.pair_key // max(n_arm, 1)).astype(np.int64)
        row = np.empty((n_head, n_arm + 1), dtype=np.int64)
        for h in range(n_head):
            lo, hi = self.head_offset[h], self.head_offset[h + 1]
            row[h] = lo + np.searchsorted(left[lo:hi], np.arange(n_arm + 1), side="left")
        lut = np.full(int(np.prod([self.values[k].size for k in range(5, 9)])), -1, dtype=np.int64)
        lut[self._arm_flat(self.arm_codes.astype(np.int64))] = np.arange(n_arm)
        object.__setattr__(self, "_row_ptr", row)
        object.__setattr__(self, "_arm_lut", lut)

    # ------------------------------------------------------------------ sizes
    @property
    def n_torso(self) -> int:
        return self.values[0].size * self.values[1].size * self.values[2].size

    @property
    def n_head(self) -> int:
        return self.values[3].size * self.values[4].size

    @property
    def n_arm(self) -> int:
        return int(self.arm_codes.shape[0])

    @property
    def n_pairs(self) -> int:
        """P: allowed (head, left, right) triples; n_poses = n_torso * P."""
        return int(self.pair_key.size)

    @property
    def n_poses(self) -> int:
        return self.n_torso * self.n_pairs

    @property
    def psi_t_wraps(self) -> bool:
        return _is_circle(self.values[2])

    def nbytes(self) -> int:
        """Bytes held by the grid's arrays (the pose set itself is implicit)."""
        arrays = (*self.values, self.arm_codes, self.pair_key, self.head_offset, self._row_ptr, self._arm_lut)
        return int(sum(a.nbytes for a in arrays))

    def _arm_flat(self, codes: np.ndarray) -> np.ndarray:
        n = [self.values[k].size for k in range(5, 9)]
        return ((codes[:, 0] * n[1] + codes[:, 1]) * n[2] + codes[:, 2]) * n[3] + codes[:, 3]

    def arm_angles(self) -> np.ndarray:
        """(A, 4) radians (φs, θs, ψs, θe) of the allowed arm combos."""
        return np.stack([self.values[5 + k][self.arm_codes[:, k]] for k in range(4)], axis=1)

    # ------------------------------------------------------------------ build
    @classmethod
    def build(cls, config: PoseGridConfig, model: BodyModel) -> PoseGrid:
        """Enumerate H from a grid configuration and a body model (§3.4.1, Appendix A.3)."""
        if not isinstance(config, PoseGridConfig):
            raise ConfigError(f"PoseGrid.build needs a PoseGridConfig, got {type(config).__name__}")
        if not isinstance(model, BodyModel):
            raise ConfigError(f"PoseGrid.build needs a BodyModel, got {type(model).__name__}")
        t0 = time.perf_counter()
        values = []
        for name in ANGLE_ROWS:
            v = angle_values(getattr(config, name))
            fixed = NEUTRAL_DEG if config.reading == "neutral_torso_head" else {}
            if config.reading == "neutral_head":
                fixed = {k: d for k, d in NEUTRAL_DEG.items() if k in ("phi_h", "psi_h")}
            if name in fixed:
                v = v[[int(np.argmin(np.abs(v - np.radians(fixed[name]))))]]
            values.append(np.ascontiguousarray(v))
        n = [v.size for v in values]
        stats: dict = {
            "raw_arm": n[5] * n[6] * n[7] * n[8],
            "torso_combos": n[0] * n[1] * n[2],
            "head_combos": n[3] * n[4],
        }
        table_rows = [angle_values(getattr(config, name)).size for name in ANGLE_ROWS]
        stats["table5_raw"] = int(np.prod(table_rows[:5], dtype=np.int64)) * stats["raw_arm"] ** 2
        stats["raw"] = stats["torso_combos"] * stats["head_combos"] * stats["raw_arm"] ** 2

        codes = np.array(list(itertools.product(*(range(k) for k in n[5:]))), dtype=np.int64).reshape(-1, 4)
        deg = np.degrees(np.stack([values[5 + k][codes[:, k]] for k in range(4)], axis=1))
        keep = inequalities_21(*deg.T) if config.inequalities else np.ones(codes.shape[0], dtype=bool)
        stats["arm_after_21"] = int(keep.sum())
        if config.dedup_straight_twist:
            keep &= ~_straight_twist_duplicates(deg, keep)
        stats["arm_after_dedup"] = int(keep.sum())
        arm_codes = np.ascontiguousarray(codes[keep].astype(np.uint8))
        n_arm = arm_codes.shape[0]
        stats["after_21"] = stats["torso_combos"] * stats["head_combos"] * stats["arm_after_21"] ** 2
        stats["after_dedup"] = stats["torso_combos"] * stats["head_combos"] * n_arm**2
        stats["seconds_tables"] = time.perf_counter() - t0

        arm_rad = np.stack([values[5 + k][arm_codes[:, k]] for k in range(4)], axis=1)
        head_rad = np.array(list(itertools.product(values[3], values[4]))).reshape(-1, 2)
        key_dtype = np.uint32 if n_arm * n_arm < 2**32 else np.uint64
        t1 = time.perf_counter()
        if config.collisions and n_arm:
            ok_l, ok_r, lr_ok = _collision_masks(model, config, arm_rad, head_rad, stats)
        else:
            ok_l = ok_r = np.ones((head_rad.shape[0], n_arm), dtype=bool)
            lr_ok = np.ones((n_arm, n_arm), dtype=bool)
        keys, offset = [], [0]
        for h in range(head_rad.shape[0]):
            mask = ok_l[h][:, None] & ok_r[h][None, :] & lr_ok
            k = np.flatnonzero(mask).astype(key_dtype)
            keys.append(k)
            offset.append(offset[-1] + k.size)
        pair_key = np.ascontiguousarray(np.concatenate(keys) if keys else np.zeros(0, key_dtype))
        stats["seconds_collisions"] = time.perf_counter() - t1
        stats["after_collisions"] = stats["torso_combos"] * int(pair_key.size)
        stats["n_poses"] = stats["after_collisions"]
        stats["seconds_build"] = time.perf_counter() - t0
        return cls(
            values=tuple(values),
            arm_codes=arm_codes,
            pair_key=pair_key,
            head_offset=np.array(offset, dtype=np.int64),
            config=config,
            body_fingerprint=model.fingerprint(),
            stats=stats,
        )

    # ------------------------------------------------------------------ decode / encode
    def _check_indices(self, indices) -> np.ndarray:
        idx = np.asarray(indices)
        if idx.dtype.kind not in "iu":
            raise ValueError(f"pose indices must be integers, got dtype {idx.dtype}")
        idx = np.ascontiguousarray(idx.reshape(-1), dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_poses):
            raise ValueError(f"pose indices must lie in [0, {self.n_poses}) (n_poses of this grid)")
        return idx

    def _split(self, idx: np.ndarray):
        t, p = np.divmod(idx, self.n_pairs) if self.n_pairs else (idx, idx)
        h = np.searchsorted(self.head_offset, p, side="right") - 1
        l, r = np.divmod(self.pair_key[p].astype(np.int64), self.n_arm)
        return t, p, h, l, r

    def codes(self, indices) -> np.ndarray:
        """(M, 3) uint16 codes (torso/head combo t * H + h, left-arm combo, right-arm combo)."""
        t, _, h, l, r = self._split(self._check_indices(indices))
        return np.stack([t * self.n_head + h, l, r], axis=1).astype(
            np.uint16 if self.n_torso * self.n_head < 2**16 else np.uint32
        )

    def index_of(self, codes) -> np.ndarray:
        """(M,) int64 pose indices of codes (M, 3) from :meth:`codes`; -1 where not allowed."""
        c = np.asarray(codes)
        if c.ndim != 2 or c.shape[1] != 3 or c.dtype.kind not in "iu":
            raise ValueError(
                f"codes must be an (M, 3) integer array (torso/head, left, right), got {c.shape} {c.dtype}"
            )
        c = c.astype(np.int64)
        th, l, r = c[:, 0], c[:, 1], c[:, 2]
        out = np.full(c.shape[0], -1, dtype=np.int64)
        valid = (
            (th >= 0) & (th < self.n_torso * self.n_head) & (l >= 0) & (l < self.n_arm) & (r >= 0) & (r < self.n_arm)
        )
        t, h = np.divmod(th[valid], self.n_head)
        key = l[valid] * self.n_arm + r[valid]
        lo, hi = self._row_ptr[h, l[valid]], self._row_ptr[h, l[valid] + 1]
        found = np.full(key.size, -1, dtype=np.int64)
        for i in range(key.size):  # segments are short (<= A); vectorised search per row
            j = lo[i] + np.searchsorted(self.pair_key[lo[i] : hi[i]], key[i])
            if j < hi[i] and self.pair_key[j] == key[i]:
                found[i] = t[i] * self.n_pairs + j
        out[valid] = found
        return out

    def poses(self, indices) -> np.ndarray:
        """(M, 13) radians (eq. 3 order) of grid poses ``indices``."""
        t, _, h, l, r = self._split(self._check_indices(indices))
        v = self.values
        n_th, n_ps, n_ph = v[1].size, v[2].size, v[4].size
        i_phi, rest = np.divmod(t, n_th * n_ps)
        i_th, i_ps = np.divmod(rest, n_ps)
        i_fh, i_sh = np.divmod(h, n_ph)
        out = np.empty((t.size, 13))
        out[:, 0], out[:, 1], out[:, 2] = v[0][i_phi], v[1][i_th], v[2][i_ps]
        out[:, 3], out[:, 4] = v[3][i_fh], v[4][i_sh]
        arm = self.arm_angles()
        out[:, 5:9] = arm[l]
        out[:, 9:13] = arm[r]
        return out

    def _check_poses(self, poses) -> np.ndarray:
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(poses, dtype=np.float64)))
        if p.ndim != 2 or p.shape[1] != 13 or not np.isfinite(p).all():
            raise ValueError(f"poses must be a finite (M, 13) array in radians (eq. 3 order), got {np.shape(poses)}")
        return p

    def nearest(self, poses, hint=None) -> np.ndarray:
        """(M,) indices of the allowable grid poses nearest to continuous poses (M, 13) rad.

        Distance: Euclidean over the 13 angles (radians), ψt taken on the
        circle when its table wraps.  Torso angles snap independently (every
        torso combo is allowed); head and arms by branch and bound over the
        allowed triples.  -1 for an empty grid.

        ``hint`` (M,) optional grid indices (-1: none): a pose whose head and arm angles are exactly those of
        its hint has the hint's head-and-arm combination as nearest (distance 0; the combinations are
        distinct), so only its torso is snapped (a grid pose turned to another camera, §3.6.1).
        """
        p = self._check_poses(poses)
        return self.nearest_turned(p, p[:, 2:3], hint)[:, 0]

    def nearest_turned(self, poses, psi_t, hint=None) -> np.ndarray:
        """(M, C) :meth:`nearest` of ``poses`` (M, 13) rad with ψt replaced by each column of ``psi_t`` (M, C) rad.

        Column c equals ``nearest(poses with ψt = psi_t[:, c], hint)``: the torso angles snap independently,
        so only ψt is snapped per column, and the head and arms (with the ``hint`` check) are found once for
        all columns (one pose seen from C cameras, §3.6.1).
        """
        p = self._check_poses(poses)
        psi = np.asarray(psi_t, dtype=np.float64)
        if psi.ndim != 2 or psi.shape[0] != p.shape[0] or not np.isfinite(psi).all():
            raise ValueError(f"psi_t must be a finite ({p.shape[0]}, C) array in radians, got shape {psi.shape}")
        if self.n_poses == 0:
            return np.full(psi.shape, -1, dtype=np.int64)
        v = self.values
        tilt = _snap(v[0], p[:, 0], False) * v[1].size + _snap(v[1], p[:, 1], False)
        out = np.empty(p.shape[0], dtype=np.int64)
        todo = np.ones(p.shape[0], dtype=bool)
        if hint is not None:
            h = np.asarray(hint, dtype=np.int64).reshape(-1)
            if h.shape != (p.shape[0],):
                raise ValueError(f"hint must hold one grid index per pose ({p.shape[0]}), got shape {h.shape}")
            known = (h >= 0) & (h < self.n_poses)
            same = np.zeros(p.shape[0], dtype=bool)
            if known.any():
                same[known] = (self.poses(h[known])[:, 3:] == p[known, 3:]).all(axis=1)
            out[same] = h[same] % self.n_pairs
            todo = ~same
        if todo.any():
            q = p[todo]
            head = np.array(list(itertools.product(self.values[3], self.values[4])))
            head = np.ascontiguousarray(head.reshape(-1, 2))
            found = np.empty(q.shape[0], dtype=np.int64)
            _k.nearest_pair_kernel(
                np.ascontiguousarray(self.arm_angles()),
                head,
                np.ascontiguousarray(q[:, 3:5]),
                np.ascontiguousarray(q[:, 5:9]),
                np.ascontiguousarray(q[:, 9:13]),
                self.pair_key.astype(np.int64),
                self.head_offset,
                self._row_ptr,
                found,
            )
            out[todo] = found
        result = np.empty(psi.shape, dtype=np.int64)
        for c in range(psi.shape[1]):
            torso = tilt * v[2].size + _snap(v[2], np.ascontiguousarray(psi[:, c]), self.psi_t_wraps)
            result[:, c] = torso * self.n_pairs + out
        return result

    def encode_poses(self, poses, atol: float = 1e-9) -> np.ndarray:
        """(M,) indices of poses that lie exactly (within ``atol`` rad) on this grid's allowed set; -1 otherwise."""
        p = self._check_poses(poses)
        idx = []
        for k in range(9):
            cols = [k] if k < 5 else [k, k + 4]
            for c in cols:
                d = p[:, c, None] - self.values[k][None, :]
                if k == 2 and self.psi_t_wraps:
                    d = (d + np.pi) % _TWO_PI - np.pi
                j = np.argmin(np.abs(d), axis=1)
                ok = np.abs(d[np.arange(p.shape[0]), j]) <= atol
                idx.append(np.where(ok, j, -1))
        i = np.stack(idx, axis=1)  # phi_t theta_t psi_t phi_h psi_h, (phi_s l, r), (theta_s l, r), ...
        on = np.all(i >= 0, axis=1)
        i = np.where(i < 0, 0, i)
        v = self.values
        t = (i[:, 0] * v[1].size + i[:, 1]) * v[2].size + i[:, 2]
        h = i[:, 3] * v[4].size + i[:, 4]
        al = self._arm_lut[self._arm_flat(i[:, [5, 7, 9, 11]])]
        ar = self._arm_lut[self._arm_flat(i[:, [6, 8, 10, 12]])]
        on &= (al >= 0) & (ar >= 0)
        codes = np.stack([t * self.n_head + h, np.maximum(al, 0), np.maximum(ar, 0)], axis=1)
        out = self.index_of(codes)
        out[~on] = -1
        return out

    def with_psi_t_shift(self, indices, k: int) -> np.ndarray:
        """Indices of the same poses with ψt moved by ``k`` grid steps (§3.6.1 look-up tables).

        Wraps around the circle when the ψt table covers it uniformly;
        otherwise a shift beyond the table gives -1.
        """
        idx = self._check_indices(indices)
        t, p = np.divmod(idx, self.n_pairs)
        n_ps = self.values[2].size
        base, i_ps = np.divmod(t, n_ps)
        j = i_ps + int(k)
        if self.psi_t_wraps:
            return (base * n_ps + j % n_ps) * self.n_pairs + p
        ok = (j >= 0) & (j < n_ps)
        return np.where(ok, (base * n_ps + j) * self.n_pairs + p, -1)

    # ------------------------------------------------------------------ coarse grid
    def coarse(self, factor: int) -> PoseGrid:
        """The coarser grid of §3.4.2 (N* exemplars): every ``factor``-th value per angle.

        Ends are always kept (ψt on a full circle has none: every
        ``factor``-th value from the first); with ``dedup_straight_twist``
        the ψs values kept for straight arms are kept too, so the result is a
        subset of this grid (its allowed poses are allowed here).
        """
        f = int(factor)
        if f < 1:
            raise ValueError(f"coarse factor must be >= 1, got {factor}")
        keep = []
        for k, v in enumerate(self.values):
            sel = set(range(0, v.size, f))
            if not (k == 2 and self.psi_t_wraps):
                sel.add(v.size - 1)
            if k == 7 and self.config.dedup_straight_twist:
                straight = self.arm_codes[self.values[8][self.arm_codes[:, 3]] == 0.0, 2]
                sel.update(int(s) for s in np.unique(straight))
            keep.append(np.array(sorted(sel), dtype=np.int64))
        remap = []
        for k, sel in enumerate(keep):
            m = np.full(self.values[k].size, -1, dtype=np.int64)
            m[sel] = np.arange(sel.size)
            remap.append(m)
        ac = self.arm_codes.astype(np.int64)
        arm_new = np.stack([remap[5 + j][ac[:, j]] for j in range(4)], axis=1)
        arm_keep = np.all(arm_new >= 0, axis=1)
        arm_map = np.full(self.n_arm, -1, dtype=np.int64)
        arm_map[arm_keep] = np.arange(int(arm_keep.sum()))
        n_arm_c = int(arm_keep.sum())
        keys, offset = [], [0]
        n_ph = self.values[4].size
        for i_fh in keep[3]:
            for i_sh in keep[4]:
                h = int(i_fh) * n_ph + int(i_sh)
                seg = self.pair_key[self.head_offset[h] : self.head_offset[h + 1]].astype(np.int64)
                l, r = np.divmod(seg, self.n_arm)
                ok = (arm_map[l] >= 0) & (arm_map[r] >= 0)
                keys.append((arm_map[l[ok]] * n_arm_c + arm_map[r[ok]]).astype(self.pair_key.dtype))
                offset.append(offset[-1] + int(ok.sum()))
        pair_key = np.ascontiguousarray(np.concatenate(keys))
        values = tuple(np.ascontiguousarray(v[s]) for v, s in zip(self.values, keep, strict=True))
        n_torso = values[0].size * values[1].size * values[2].size
        stats = {"coarse_factor": f * self.coarse_factor, "n_arm": n_arm_c, "n_poses": n_torso * pair_key.size}
        return PoseGrid(
            values=values,
            arm_codes=np.ascontiguousarray(arm_new[arm_keep].astype(np.uint8)),
            pair_key=pair_key,
            head_offset=np.array(offset, dtype=np.int64),
            config=self.config,
            body_fingerprint=self.body_fingerprint,
            stats=stats,
            coarse_factor=f * self.coarse_factor,
        )

    # ------------------------------------------------------------------ file form
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict]:
        """Plain contiguous arrays and a JSON-able metadata dict (config, body fingerprint, stats)."""
        arrays = {f"values_{name}": np.ascontiguousarray(v) for name, v in zip(ANGLE_ROWS, self.values, strict=True)}
        arrays.update(arm_codes=self.arm_codes, pair_key=self.pair_key, head_offset=self.head_offset)
        meta = {
            "config": to_table(self.config),
            "body_fingerprint": self.body_fingerprint,
            "coarse_factor": self.coarse_factor,
            "stats": {k: (float(v) if isinstance(v, float) else int(v)) for k, v in self.stats.items()},
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> PoseGrid:
        """Inverse of :meth:`to_arrays` (arrays may be memory-mapped HDF5 datasets read into numpy)."""
        try:
            values = tuple(np.ascontiguousarray(arrays[f"values_{n}"], dtype=np.float64) for n in ANGLE_ROWS)
            arm_codes = np.ascontiguousarray(arrays["arm_codes"], dtype=np.uint8)
            pair_key = np.ascontiguousarray(arrays["pair_key"])
            head_offset = np.ascontiguousarray(arrays["head_offset"], dtype=np.int64)
            config = from_table(PoseGridConfig, dict(meta["config"]), "pose grid metadata")
            fingerprint = str(meta["body_fingerprint"])
        except KeyError as exc:
            raise LibraryError(
                f"pose grid arrays/metadata lack {exc}; the library file is incomplete, rebuild it"
            ) from None
        if arm_codes.ndim != 2 or arm_codes.shape[1] != 4 or pair_key.dtype.kind != "u":
            raise LibraryError("pose grid: arm_codes must be (A, 4) uint8 and pair_key unsigned; rebuild the library")
        if pair_key.size and int(pair_key.max()) >= arm_codes.shape[0] ** 2:
            raise LibraryError("pose grid: pair_key refers to arm combos that do not exist; the file is corrupt")
        return cls(
            values=values,
            arm_codes=arm_codes,
            pair_key=pair_key,
            head_offset=head_offset,
            config=config,
            body_fingerprint=fingerprint,
            stats=dict(meta.get("stats", {})),
            coarse_factor=int(meta.get("coarse_factor", 1)),
        )


def _straight_twist_duplicates(deg: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """(n,) bool: straight arms (θe = 0) whose twist ψs is not the allowed value nearest 0° of their (φs, θs)."""
    dup = np.zeros(deg.shape[0], dtype=bool)
    straight = keep & (np.abs(deg[:, 3]) <= _ATOL)
    groups: dict[tuple[float, float], list[int]] = {}
    for i in np.flatnonzero(straight):
        groups.setdefault((deg[i, 0], deg[i, 1]), []).append(int(i))
    for members in groups.values():
        best = min(members, key=lambda i: (abs(deg[i, 2]), deg[i, 2]))
        dup[[i for i in members if i != best]] = True
    return dup


def _collision_masks(model, config, arm_rad, head_rad, stats):
    """Per-side arm masks (H, A) and the left-right mask (A, A): True where allowed."""
    n_arm, n_head = arm_rad.shape[0], head_rad.shape[0]
    groups = _split_pairs(collision_pairs())
    samples = collision_samples(model.sq_params, spacing=config.collision_spacing_m)
    margin = config.collision_margin
    ok = {}
    transforms = {}
    for h in range(n_head):
        poses = np.zeros((n_arm, 13))
        poses[:, 0] = poses[:, 1] = np.pi / 2  # upright torso: collisions do not depend on the torso angles
        poses[:, 3:5] = head_rad[h]
        poses[:, 5:9] = arm_rad
        poses[:, 9:13] = arm_rad
        tr = forward_kinematics(model, poses, np.zeros((n_arm, 3))).part_transforms
        if h == 0:
            transforms = tr
            for s in "lr":
                ok[f"{s}_body"] = ~pairs_collide(model.sq_params, tr, groups[f"{s}_body"], samples, margin).any(1)
        for s in "lr":
            hit = pairs_collide(model.sq_params, tr, groups[f"{s}_head"], samples, margin).any(1)
            ok.setdefault(f"{s}_head", np.empty((n_head, n_arm), dtype=bool))[h] = ~hit
    ok_l = ok["l_body"][None, :] & ok["l_head"]
    ok_r = ok["r_body"][None, :] & ok["r_head"]
    cand_l, cand_r = np.flatnonzero(ok["l_body"]), np.flatnonzero(ok["r_body"])
    hit = np.zeros((cand_l.size, cand_r.size), dtype=bool)
    if cand_l.size and cand_r.size and groups["lr"].size:
        s = samples
        _k.arm_pairs_collide_kernel(
            s.sq_params, s.radius, s.box, s.points, s.patch_centre, s.patch_radius, s.patch_start, s.part_patch,
            np.ascontiguousarray(transforms[:, 3:6]), np.ascontiguousarray(transforms[:, 6:9]),
            cand_l, cand_r, groups["lr"], 1.0 - float(margin), hit,
        )  # fmt: skip
    lr_ok = np.zeros((n_arm, n_arm), dtype=bool)
    lr_ok[np.ix_(cand_l, cand_r)] = ~hit
    stats["arm_body_collision_rate_l"] = float(1.0 - ok["l_body"].mean())
    stats["arm_body_collision_rate_r"] = float(1.0 - ok["r_body"].mean())
    stats["arm_head_collision_rate_l"] = float(1.0 - ok["l_head"].mean())
    stats["lr_pairs_tested"] = int(hit.size)
    stats["lr_collision_rate"] = float(hit.mean()) if hit.size else 0.0
    return ok_l, ok_r, lr_ok
