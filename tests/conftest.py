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


@pytest.fixture(scope="session", autouse=True)
def library_verification_cache(tmp_path_factory):
    """Libraries found intact are remembered in a cache of this test session, not the user's."""
    import os

    old = os.environ.get("MVPOSE_CACHE_DIR")
    os.environ["MVPOSE_CACHE_DIR"] = str(tmp_path_factory.mktemp("mvpose-cache"))
    yield
    if old is None:
        os.environ.pop("MVPOSE_CACHE_DIR", None)
    else:
        os.environ["MVPOSE_CACHE_DIR"] = old
