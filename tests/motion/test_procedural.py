import numpy as np
import pytest

from mvpose.body.kinematics import keypoints
from mvpose.motion import procedural as pm
from mvpose.motion.retarget import ANGLE_BOUNDS


@pytest.fixture(scope="module")
def mixed():
    return pm.generate_motion(11, 30.0, 20.0)


def test_deterministic(mixed):
    again = pm.generate_motion(11, 30.0, 20.0)
    for name in ("poses", "roots", "legs"):
        assert np.array_equal(getattr(mixed, name), getattr(again, name))
    other = pm.generate_motion(12, 30.0, 20.0)
    assert not np.array_equal(mixed.poses, other.poses)
    assert mixed.n_frames == 601 and mixed.frame_rate == 20.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_continuous_bounded_and_human_speeds(body, seed):
    clip = pm.generate_motion(seed, 25.0, 20.0)
    kp = keypoints(body, clip.poses, clip.roots)
    step = np.linalg.norm(np.diff(kp, axis=0), axis=-1)
    assert step.max() < 0.2  # < 4 m/s for every keypoint at 20 Hz
    wrist_speed = step[:, [4, 7]] * clip.frame_rate
    assert np.percentile(wrist_speed, 99) < 3.0
    assert np.linalg.norm(np.diff(clip.legs, axis=0), axis=-1).max() < 0.4
    bounded = np.isfinite(ANGLE_BOUNDS[:, 0])
    p = clip.poses[:, bounded]
    assert (p >= ANGLE_BOUNDS[bounded, 0]).all() and (p <= ANGLE_BOUNDS[bounded, 1]).all()


def test_double_turn(body):
    clip = pm.generate_motion(5, 12.0, 20.0, [pm.DOUBLE_TURN], start_heading=0.3)
    psi = clip.poses[:, 2]
    assert psi[0] == pytest.approx(0.3)
    turned = np.abs(psi - psi[0]) >= np.radians(720) - 1e-9
    moving = np.abs(np.diff(psi)) > 1e-6
    first = np.argmax(moving)
    assert turned.any() and (np.argmax(turned) - first) / clip.frame_rate <= 10.0
    # Feet step in place while turning: ankles lift, the hips stay put.
    assert clip.legs[:, :, 2, 2].max() > pm.ANKLE_HEIGHT + 0.03
    assert np.ptp(clip.legs[:, :, 0, :2].mean(1), axis=0).max() < 0.25


def test_walk_moves_at_walking_speed():
    clip = pm.generate_motion(8, 8.0, 20.0, [pm.WALK], start_position=(1.0, -0.5))
    hip = clip.legs[:, :, 0].mean(1)
    speed = np.linalg.norm(np.diff(hip[:, :2], axis=0), axis=-1) * clip.frame_rate
    walking = speed > 0.05
    assert 1.0 - 1e-6 <= speed.max() <= 1.4 + 1e-6
    dist = np.linalg.norm(hip[-1, :2] - hip[0, :2])
    assert dist == pytest.approx(speed[walking].sum() / clip.frame_rate, rel=0.05)
    assert dist >= 1.5 and np.linalg.norm(hip[-1, :2] - [1.0, -0.5]) <= 2.0 + 1e-9
    bob = hip[1:][walking, 2]
    assert 0.015 < np.ptp(bob) < 0.035
    # The torso faces the walking direction.
    d = hip[-1, :2] - hip[0, :2]
    i = np.argmax(speed)
    assert np.cos(clip.poses[i, 2] - np.arctan2(d[1], d[0])) > 0.999


def test_activities_and_errors():
    for name in pm.ACTIVITIES:
        clip = pm.generate_motion(1, 4.0, 10.0, [name])
        assert np.isfinite(clip.poses).all() and clip.n_frames == 41
    with pytest.raises(ValueError, match="unknown activities"):
        pm.generate_motion(1, 4.0, 10.0, ["moonwalk"])
    with pytest.raises(ValueError, match="duration_s"):
        pm.generate_motion(1, 0.0, 10.0)


def test_min_jerk_closed_form():
    tau = np.linspace(0, 1, 11)
    assert np.allclose(pm.min_jerk(tau), 10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    # Peak speed of the profile is 1.875 (used for the transition lengths).
    h = 1e-6
    assert (pm.min_jerk(np.array([0.5 + h])) - pm.min_jerk(np.array([0.5 - h])))[0] / (2 * h) == (pytest.approx(1.875))


def test_walking_in_a_small_area_terminates_and_stays_inside():
    # Regression: the walk target was drawn by rejection and never found one in a small disc.
    from mvpose.motion.procedural import generate_motion

    clip = generate_motion(3, 8.0, 20.0, activities=["walk", "walk", "walk"], area_radius=1.2)
    assert np.linalg.norm(clip.roots[:, :2], axis=1).max() < 1.2 + 0.3


def test_balance_leans_the_torso_beyond_table_5_and_spreads_the_arms():
    for seed in range(4):
        clip = pm.generate_motion(seed, 3.0, 20.0, [pm.BALANCE])
        held = clip.poses[30:45]  # the key pose is reached after ~1 s and held ≥ 1.5 s
        lean = np.degrees(np.abs(held[:, 0] - np.pi / 2))
        assert lean.min() > 10.0 and lean.max() <= 30.0 + 1e-6, lean
        elevation = np.degrees(held[:, [6, 10]])
        assert (elevation > 45.0).all() and (elevation < 135.0).all(), elevation
