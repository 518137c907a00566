"""The trained models of a library and their ``models`` section in the library file.

``mvpose train`` (:func:`mvpose.train.train.train_models`) learns three
models; ``mvpose estimate`` reads them.  They live in this layer, which both
import, so that the online cascade never imports the trainer:

* ``matching``: :class:`mvpose.models.matching_likelihoods.MatchingLikelihoods` (eq. 5, τ_l);
* ``selection``: :class:`mvpose.models.selection_pdfs.SelectionPdfs` (eq. 6);
* ``transition``: :class:`mvpose.models.transition_model.TransitionModel` (eq. 17).

Storage: one ``models`` section of datasets ``<part>.<name>`` (each model's
``to_arrays()``), with a ``models_provenance`` attribute (JSON), either in the
library file itself (rewritten atomically, every other section and attribute
kept) or in a separate model file that also records the library's identity, so
that :func:`load_models` refuses it for another library.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose.errors import LibraryError

MODELS_SECTION = "models"
MODEL_PARTS = ("matching", "selection", "transition")


@dataclass(frozen=True, eq=False)
class TrainedModels:
    """The three learned models and their provenance (a JSON-able dict)."""

    matching: object  # MatchingLikelihoods
    selection: object  # SelectionPdfs
    transition: object  # TransitionModel
    provenance: dict = field(default_factory=dict)


def models_to_arrays(models: TrainedModels) -> dict[str, np.ndarray]:
    """The ``models`` section: ``<part>.<name>`` datasets of the three models."""
    out = {}
    for part in MODEL_PARTS:
        for name, a in getattr(models, part).to_arrays().items():
            out[f"{part}.{name}"] = np.asarray(a)
    return out


def _split_parts(arrays: dict, where: str) -> dict[str, dict[str, np.ndarray]]:
    parts: dict[str, dict[str, np.ndarray]] = {p: {} for p in MODEL_PARTS}
    for key, a in arrays.items():
        part, _, name = key.partition(".")
        if part in parts:
            parts[part][name] = np.asarray(a) if np.ndim(a) else np.asarray(a)[()]
    missing = [p for p, v in parts.items() if not v]
    if missing:
        raise LibraryError(f"{where}: the models section lacks {missing}; rerun `mvpose train`")
    return parts


def _library_tree_signature(lib) -> dict:
    return {
        "identity_fingerprint": lib.attrs.get("identity_fingerprint"),
        "body_fingerprint": lib.attrs.get("body_fingerprint"),
        "level_offsets": [int(v) for v in np.asarray(lib.array("tree", "level_offsets"))],
    }


def write_models(library_path: str | Path, models: TrainedModels, out: str | Path | None = None) -> Path:
    """Write ``models`` into the library file (atomic rewrite, all else kept) or into the model file ``out``."""
    from mvpose.library.build import open_library
    from mvpose.library.library_file import rewrite_library, write_library

    lib = open_library(library_path)
    section = models_to_arrays(models)
    if out is None:
        return rewrite_library(lib, {MODELS_SECTION: section}, {"models_provenance": models.provenance})
    attrs = dict(lib.attrs)
    extra = {"models_provenance": models.provenance, "model_file": True,
             "library": {"path": str(Path(library_path).resolve()), **_library_tree_signature(lib)}}  # fmt: skip
    return write_library(
        Path(out), {MODELS_SECTION: section}, config=lib.config, body=lib.body,
        body_fingerprint=attrs["body_fingerprint"], identity_fingerprint=attrs["identity_fingerprint"],
        extra_attrs=extra,
    )  # fmt: skip


def load_models(library, model_path: str | Path | None = None) -> TrainedModels:
    """The models trained for a library: from its ``models`` section, or from the model file ``model_path``.

    ``library``: the library file's path, or the library already opened
    (:class:`~mvpose.library.library_file.LibraryFile`, as ``mvpose estimate``
    holds it), which is read without opening the file again.  A model file
    written for another library (other identity fingerprint, body model or
    tree) is refused with a :class:`LibraryError`.
    """
    from mvpose.library.build import open_library
    from mvpose.library.library_file import LibraryFile
    from mvpose.models.matching_likelihoods import MatchingLikelihoods
    from mvpose.models.selection_pdfs import SelectionPdfs
    from mvpose.models.transition_model import TransitionModel

    if isinstance(library, LibraryFile):
        lib, library_path = library, library.path
    else:
        lib, library_path = open_library(library), library
    if model_path is None:
        src = lib
        if not lib.has(MODELS_SECTION):
            raise LibraryError(
                f"{library_path} holds no trained models; run `mvpose train --library {library_path} --seqs ...`"
            )
    else:
        src = LibraryFile.open(model_path, verify=True)
        info = json.loads(src.attrs.get("library", "null") or "null")
        if not src.attrs.get("model_file") or not isinstance(info, dict):
            raise LibraryError(f"{model_path} is not an mvpose model file (write one with `mvpose train --out`)")
        want = _library_tree_signature(lib)
        have = {k: info.get(k) for k in want}
        if have != want:
            what = [k for k in want if have[k] != want[k]]
            raise LibraryError(
                f"{model_path} was trained for another library ({info.get('path')}; differs in {', '.join(what)}) "
                f"than {library_path}; retrain with `mvpose train --library {library_path} --out {model_path}`"
            )
    parts = _split_parts(src.arrays(MODELS_SECTION), str(src.path))
    prov = json.loads(src.attrs.get("models_provenance", "{}"))
    try:
        return TrainedModels(
            MatchingLikelihoods.from_arrays(parts["matching"]),
            SelectionPdfs.from_arrays(parts["selection"]),
            TransitionModel.from_arrays(parts["transition"]),
            prov,
        )
    except ValueError as exc:
        raise LibraryError(f"{src.path}: the trained models are malformed ({exc}); rerun `mvpose train`") from None


__all__ = [
    "MODELS_SECTION",
    "MODEL_PARTS",
    "TrainedModels",
    "load_models",
    "models_to_arrays",
    "write_models",
]
