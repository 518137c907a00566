"""``mvpose fetch-demo pose2sim DIR``: the Pose2Sim demo trial as a sequence folder, from PyPI.

The ``pose2sim`` wheel (BSD-3-Clause) ships four calibrated videos of a person
balancing in a cluttered lab in ``Pose2Sim/Demo_SinglePerson/``.  We download
that wheel with pip (no install, no dependencies), unpack just the videos and
the Qualisys calibration, convert the calibration to the Pose2Sim TOML layout,
and write ``sequence.toml`` (60 fps) and the licence next to them, so that the
folder follows the sequence-folder contract (docs/contracts.md).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from mvpose.cameras.calibration_qca import read_qca
from mvpose.cameras.calibration_toml import write_calibration
from mvpose.config.toml_writer import toml_text
from mvpose.errors import SequenceError

POSE2SIM_VERSION = "0.10.49"
DEMO_PREFIX = "Pose2Sim/Demo_SinglePerson/"
DEMO_FRAME_RATE = 60.0


def download_pose2sim_wheel(dest_dir: Path, version: str = POSE2SIM_VERSION, python: str = sys.executable) -> Path:
    """``pip download pose2sim==version --no-deps`` into dest_dir; returns the wheel's path."""
    cmd = [
        python,
        "-m",
        "pip",
        "download",
        f"pose2sim=={version}",
        "--no-deps",
        "--only-binary=:all:",
        "-d",
        str(dest_dir),
        "-q",
    ]
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SequenceError(f"could not run pip to download pose2sim {version}: {exc}") from None
    wheels = sorted(Path(dest_dir).glob(f"pose2sim-{version}-*.whl"))
    if run.returncode != 0 or not wheels:
        tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
        raise SequenceError(
            f"pip could not download pose2sim {version} ({' / '.join(tail) or 'no wheel'}); check the network "
            "access to PyPI, or download the wheel yourself and pass it with --wheel"
        )
    return wheels[0]


def unpack_pose2sim_demo(wheel: str | Path, dest: str | Path, *, overwrite: bool = False) -> Path:
    """Lay out the demo trial of a pose2sim wheel as a sequence folder ``dest``; returns ``dest``."""
    wheel, dest = Path(wheel), Path(dest)
    if dest.exists() and any(dest.iterdir()) and not overwrite:
        raise SequenceError(f"{dest} exists and is not empty; choose another folder or pass --overwrite")
    try:
        zf = zipfile.ZipFile(wheel)
    except (OSError, zipfile.BadZipFile) as exc:
        raise SequenceError(f"{wheel} is not a readable wheel (zip) file: {exc}") from None
    with zf:
        names = zf.namelist()
        videos = sorted(n for n in names if n.startswith(DEMO_PREFIX + "videos/") and n.endswith(".mp4"))
        calib = [n for n in names if n.startswith(DEMO_PREFIX + "calibration/") and n.endswith(".qca.txt")]
        if not videos or len(calib) != 1:
            raise SequenceError(
                f"{wheel} has no {DEMO_PREFIX} trial with videos and one .qca.txt calibration "
                f"({len(videos)} videos, {len(calib)} calibrations found); is it a pose2sim {POSE2SIM_VERSION} wheel?"
            )
        licence = [n for n in names if "dist-info" in n and Path(n).name.upper().startswith("LICEN")]
        tmp = dest.with_name(dest.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / "videos").mkdir(parents=True)
        for n in videos:
            (tmp / "videos" / Path(n).name).write_bytes(zf.read(n))
        (tmp / "calibration.qca.txt").write_bytes(zf.read(calib[0]))
        if licence:
            (tmp / "LICENSE-pose2sim.txt").write_bytes(zf.read(licence[0]))
    cameras = read_qca(tmp / "calibration.qca.txt")
    write_calibration(tmp / "calibration.toml", cameras)
    (tmp / "sequence.toml").write_text(
        toml_text(
            {
                "frame_rate": DEMO_FRAME_RATE,
                "up_axis": "+Z",
                "notes": f"Pose2Sim 'Demo_SinglePerson' trial from the pose2sim wheel {wheel.name} (BSD-3-Clause, "
                "see LICENSE-pose2sim.txt); calibration converted from calibration.qca.txt",
            }
        )
    )
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)
    return dest


def fetch_pose2sim_demo(dest: str | Path, *, wheel: str | Path | None = None, overwrite: bool = False) -> Path:
    """Download (unless ``wheel`` is given) and unpack the Pose2Sim demo trial into ``dest``."""
    if wheel is not None:
        return unpack_pose2sim_demo(wheel, dest, overwrite=overwrite)
    with tempfile.TemporaryDirectory() as tmp:
        return unpack_pose2sim_demo(download_pose2sim_wheel(Path(tmp)), dest, overwrite=overwrite)
