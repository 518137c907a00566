"""Random but realistic cameras for tests (seeded by the caller's rng)."""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera

SIZES = ((1920, 1080), (1088, 1920), (1280, 720), (640, 480))
TARGET = np.array([0.0, 0.0, 1.0])


def look_at_rotation(centre: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """World->camera rotation of a camera at ``centre`` looking at ``target`` (+Z up)."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    return np.vstack([x, y, z])


def random_distortion(rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    return strength * np.array(
        [
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.1, 0.1),
            rng.uniform(-2e-3, 2e-3),
            rng.uniform(-2e-3, 2e-3),
            rng.uniform(-0.05, 0.05),
        ]
    )


def random_camera(
    rng: np.random.Generator,
    name: str = "cam",
    azimuth: float | None = None,
    distortion: float = 1.0,
) -> PinholeCamera:
    """A camera 3-6 m from the target (0, 0, 1), 1.5-3 m high, random roll."""
    az = rng.uniform(-np.pi, np.pi) if azimuth is None else azimuth
    radius = rng.uniform(3.0, 6.0)
    centre = np.array([radius * np.cos(az), radius * np.sin(az), rng.uniform(1.5, 3.0)])
    target = TARGET + rng.uniform(-0.2, 0.2, 3)
    R = look_at_rotation(centre, target, rng.uniform(-0.2, 0.2))
    w, h = SIZES[rng.integers(len(SIZES))]
    f = rng.uniform(0.8, 1.6) * max(w, h)
    K = np.array(
        [
            [f, 0.0, w / 2 + rng.uniform(-20, 20)],
            [0.0, f * rng.uniform(0.99, 1.01), h / 2 + rng.uniform(-20, 20)],
            [0.0, 0.0, 1.0],
        ]
    )
    return PinholeCamera(name, (w, h), K, random_distortion(rng, distortion), R, -R @ centre)


def random_rig(rng: np.random.Generator, n: int, distortion: float = 1.0) -> list[PinholeCamera]:
    """n cameras spread around the target (azimuths roughly evenly spaced)."""
    base = rng.uniform(-np.pi, np.pi)
    return [
        random_camera(rng, f"cam_{i + 1:02d}", base + 2 * np.pi * i / n + rng.uniform(-0.3, 0.3), distortion)
        for i in range(n)
    ]


def random_points(rng: np.random.Generator, m: int, half: float = 0.6) -> np.ndarray:
    """m points in a cube of half-size ``half`` metres around the target."""
    return TARGET + rng.uniform(-half, half, (m, 3))
