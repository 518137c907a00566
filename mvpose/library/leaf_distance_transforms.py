"""The leaf exemplars' distance transforms, rendered once at build time and stored in the library.

Pose selection (§3.5) scores every matched leaf with the bi-directional chamfer distance, whose
image → exemplar half reads the leaf prototype's distance transform (DT) under the image's edge
pixels.  Rendered on demand, a new leaf costs about 150 µs (silhouette, edges and exact DT of a
96 × 96 exemplar), and a sequence's first frames meet thousands of new leaves (docs/estimate_speed.md).
Stored in the library's ``leaf_dts`` section, contiguous and uncompressed, they are memory-mapped
from the file and cost nothing per frame.

Section ``leaf_dts``:

* ``dts`` (n_leaves, H, W), the exemplar DT dtype (uint8 steps of ``dt_scale`` px, or float32 px):
  row k is the DT of leaf node ``level_offsets[-2] + k`` of the tree, exactly what
  :meth:`~mvpose.library.exemplars.ExemplarRenderer.distance_transforms` gives for its prototype
  pose (the same kernel);
* ``dt_scale`` (1,) float64: pixels per stored unit.

The section is optional (``[build] store_leaf_dts``): without it the estimator renders leaves on demand
into its cache, with the same results.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mvpose.errors import LibraryError
from mvpose.thread_jobs import imap_in_threads

SECTION = "leaf_dts"


class NoStoredLeafDTsWarning(UserWarning):
    """The library stores no leaf DTs: pose selection renders them on demand (the same results, slower)."""


#: Leaves rendered per job (a job fills its rows of the output in place).
_CHUNK = 512


def render_leaf_distance_transforms(
    renderer, grid, tree, *, n_jobs: int = 1, progress: Callable[[int, int], None] | None = None
) -> dict[str, np.ndarray]:
    """The ``leaf_dts`` section for ``tree``: every leaf prototype's DT, rendered by ``renderer``.

    ``renderer`` : :class:`~mvpose.library.exemplars.ExemplarRenderer` of the library's exemplar
    configuration; ``grid`` : its :class:`~mvpose.library.pose_grid.PoseGrid`; ``tree`` : its
    :class:`~mvpose.library.exemplar_tree.ExemplarTree`.  ``n_jobs`` threads render chunks side by side
    (the kernel releases the GIL; the same DTs for any value).  ``progress(done, total)`` counts leaves.
    """
    leaf0 = int(tree.level_offsets[-2])
    prototypes = np.asarray(tree.prototype[leaf0:], dtype=np.int64)
    n = int(prototypes.size)
    w, h = (int(s) for s in renderer.image_size)
    dts = np.empty((n, h, w), dtype=renderer.dt_dtype)
    bounds = [(a, min(n, a + _CHUNK)) for a in range(0, n, _CHUNK)]

    def render(bound: tuple[int, int]) -> int:
        a, b = bound
        dts[a:b] = renderer.distance_transforms(grid.poses(prototypes[a:b]))
        return b

    if progress is not None:
        progress(0, n)
    for b in imap_in_threads(render, bounds, n_jobs):  # in order, on this thread: the progress callback needs no lock
        if progress is not None:
            progress(b, n)
    return {"dts": dts, "dt_scale": np.array([float(renderer.dt_scale)], dtype=np.float64)}


def stored_leaf_distance_transforms(lib, tree, renderer) -> np.ndarray | None:
    """The library's stored leaf DTs (memory-mapped, (n_leaves, H, W)), or None when it has none.

    Checked against the tree and the exemplar configuration the library records; a section that does
    not match them is refused with a :class:`LibraryError` that says to rebuild.
    """
    if not lib.has(SECTION):
        return None
    if not (lib.has(SECTION, "dts") and lib.has(SECTION, "dt_scale")):
        raise LibraryError(f"{lib.path}: its '{SECTION}' section is incomplete (needs dts and dt_scale); rebuild it")
    dts = np.asarray(lib.array(SECTION, "dts"))
    scale = np.asarray(lib.array(SECTION, "dt_scale"), dtype=np.float64).reshape(-1)
    n_leaves = int(tree.n_nodes) - int(tree.level_offsets[-2])
    w, h = (int(s) for s in renderer.image_size)
    problems = []
    if dts.shape != (n_leaves, h, w):
        problems.append(f"shape {dts.shape}, the tree and exemplars need {(n_leaves, h, w)}")
    if dts.dtype != renderer.dt_dtype:
        problems.append(f"dtype {dts.dtype}, the exemplar configuration needs {renderer.dt_dtype}")
    if scale.size != 1 or scale[0] != float(renderer.dt_scale):
        problems.append(f"dt_scale {scale.tolist()}, the exemplar configuration needs {renderer.dt_scale}")
    if problems:
        raise LibraryError(
            f"{lib.path}: the stored leaf distance transforms do not match its tree and exemplar configuration ("
            + "; ".join(problems)
            + "); rebuild the library with `mvpose build-library`"
        )
    return dts


def add_leaf_distance_transforms(
    library_path, *, n_jobs: int = 1, progress: Callable[[int, int], None] | None = None
) -> bool:
    """Store the leaf DTs in a library built without them (rewritten atomically, all else kept).

    For libraries built before the section existed, or with ``[build] store_leaf_dts = false``: seconds of
    rendering instead of a rebuild (the paper library's tree takes hours).  The DTs are rendered with the
    body model and exemplar configuration the library records, as a build would.  Returns False, and
    changes nothing, when the library already stores them (checked against its tree); raises
    :class:`LibraryError` for a file that is not a library (a model file of ``mvpose train --out``).
    """
    from mvpose.body.body_model import body_model_from_dict
    from mvpose.library.exemplars import ExemplarRenderer
    from mvpose.library.library_config import ExemplarConfig
    from mvpose.library.library_file import LibraryFile, rewrite_library

    lib = LibraryFile.open(library_path)
    attrs = dict(lib.attrs)
    if attrs.get("model_file") or not lib.has("tree"):
        raise LibraryError(
            f"{lib.path} is a model file of `mvpose train --out`, not a library: pass the library it was trained for"
        )
    model = body_model_from_dict(lib.body, f"{lib.path} (its body model)")
    if model.fingerprint() != attrs.get("body_fingerprint"):
        raise LibraryError(f"{lib.path}: its recorded body model does not match its fingerprint; rebuild it")
    renderer = ExemplarRenderer(model, ExemplarConfig(**lib.config["exemplars"]))
    tree = lib.exemplar_tree()
    if stored_leaf_distance_transforms(lib, tree, renderer) is not None:
        return False
    section = render_leaf_distance_transforms(renderer, lib.pose_grid(), tree, n_jobs=n_jobs, progress=progress)
    rewrite_library(lib, {SECTION: section})
    return True
