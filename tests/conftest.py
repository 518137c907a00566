"""Session-wide fixtures shared by several test folders."""

from pathlib import Path

import pytest

#: A simulated complex environment (textured clutter, lossy frames against lossless plates, light drift and
#: -10 % steps, a bystander, a camouflaged capsule body), 3 cameras at 320 x 240, 10 frames.
HARD = {
    "seed": 11,
    "frame_rate": 20.0,
    "truth_masks": True,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {
        "distractor_people": 1,
        "train": False,
        "lighting_steps": 2,
        "lighting_step_size": [0.1, 0.1],
        "lighting_step_sign": "down",
        "lighting_drift_amplitude": 0.12,
        "clutter": 0.7,
        "lossy_quality": 30,
        "bystanders": 1,
        "subject_body": "capsule",
        "camouflage": 0.5,
    },
    "sequences": [{"name": "hard", "actor": 1, "outfit": 2, "duration_s": 0.5, "activities": ["wave_right"]}],
}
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


@pytest.fixture(scope="session")
def hard_sequence(tmp_path_factory) -> Path:
    """Path of the :data:`HARD` sequence folder (videos, lossless plates, truth masks), simulated once."""
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    (summary,) = simulate(simulation_config_from_dict(HARD, "hard-test.toml"), tmp_path_factory.mktemp("hard"))
    return summary.path


@pytest.fixture(scope="session")
def clean_sequence(tmp_path_factory) -> Path:
    """The :data:`HARD` sequence's subject and motion in a plain scene (no effect): footage the plain
    pre-processing handles."""
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    clean = {k: v for k, v in HARD.items() if k != "effects"}
    (summary,) = simulate(simulation_config_from_dict(clean, "clean-test.toml"), tmp_path_factory.mktemp("clean"))
    return summary.path
