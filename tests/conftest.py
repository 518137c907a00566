"""Session-wide fixtures shared by several test folders."""

from pathlib import Path

import pytest

TINY_LIBRARY_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "library" / "tiny.toml"


@pytest.fixture(scope="session")
def tiny_library_path(tmp_path_factory) -> Path:
    """The tiny preset's library, built once per test session (copy it before writing into it)."""
    from mvpose.library.build import build_library
    from mvpose.library.library_config import load_library_config

    path = tmp_path_factory.mktemp("tiny-library") / "tiny.h5"
    build_library(load_library_config(TINY_LIBRARY_CONFIG), path)
    return path
