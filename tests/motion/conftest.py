from __future__ import annotations

from pathlib import Path

import pytest

from mvpose.body.body_model import load_body_model

SHARED_BVH = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap-bandai-namco" / "bvh"
needs_shared = pytest.mark.skipif(not SHARED_BVH.is_dir(), reason=f"shared BVH takes not found at {SHARED_BVH}")


@pytest.fixture(scope="session")
def body():
    return load_body_model()
