import dataclasses

import pytest

from mvpose.simulate.sim_config import SequenceSpec, simulation_config_from_dict

TINY = {
    "seed": 5,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {"distractor_people": 1, "lighting_steps": 1},
    "sequences": [{"name": "tiny", "actor": 1, "outfit": 2, "duration_s": 0.4, "activities": ["wave_right"]}],
}


@pytest.fixture(scope="session")
def tiny_config():
    return simulation_config_from_dict(TINY, "tiny.toml")


@pytest.fixture(scope="session")
def tiny_sequence(tiny_config, tmp_path_factory):
    """One tiny simulated sequence written as PNG frames (8 frames, 3 cameras, 320x240)."""
    from mvpose.simulate.simulator import simulate

    out = tmp_path_factory.mktemp("sim")
    (summary,) = simulate(tiny_config, out, images=True, preview=True)
    return summary


@pytest.fixture(scope="session")
def two_person_config(tiny_config):
    spec = SequenceSpec(name="duo", actor=2, outfit=0, duration_s=0.2, extra_persons=1)
    return dataclasses.replace(tiny_config, sequences=(spec,))
