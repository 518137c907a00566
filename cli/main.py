"""Entry point of the ``mvpose`` command.

Commands are imported lazily, so ``mvpose --help`` and ``mvpose --version``
answer without importing numpy-heavy modules or compiling kernels.
"""

from __future__ import annotations

import importlib

import click

from mvpose import __version__

# name -> (module, attribute, one-line help shown by `mvpose --help`)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "build-library": (
        "mvpose_cli.library_commands",
        "build_library_command",
        "Build the 2D pose exemplar library (pose grid, exemplar tree) into one HDF5 file.",
    ),
    "add-leaf-dts": (
        "mvpose_cli.library_commands",
        "add_leaf_dts_command",
        "Store the leaf exemplars' distance transforms in a library built without them (no rebuild).",
    ),
    "estimate": (
        "mvpose_cli.estimate_command",
        "estimate_command",
        "Recover 3D upper-body poses for every frame of a sequence (single-frame cascade).",
    ),
    "detect-keypoints": (
        "mvpose_cli.detect_command",
        "detect_keypoints_command",
        "Detect 2D body landmarks in each camera's video with MediaPipe Pose (the optional extra 'keypoints').",
    ),
    "eval": (
        "mvpose_cli.eval_command",
        "eval_command",
        "Score estimates against ground truth (eq. 7, cm): tables, plots and a Markdown report.",
    ),
    "fetch-demo": (
        "mvpose_cli.fetch_command",
        "fetch_demo_command",
        "Fetch real demo footage (the Pose2Sim trial from PyPI) as a sequence folder.",
    ),
    "render": (
        "mvpose_cli.render_command",
        "render_command",
        "Draw estimated poses over the camera views (overlay video, PNG frames) and plot the 3D trajectories.",
    ),
    "simulate": (
        "mvpose_cli.simulate_command",
        "simulate_command",
        "Write synthetic multi-view sequences with exact ground truth.",
    ),
    "train": (
        "mvpose_cli.train_command",
        "train_command",
        "Learn the matching likelihoods, pose-selection PDFs and transition model from labelled sequences.",
    ),
    "check-objective": (
        "mvpose_cli.objective_command",
        "check_objective_command",
        "Tell a search failure from an objective failure: eq. 9 of the estimate vs the reference, per frame.",
    ),
    "check-sequence": (
        "mvpose_cli.sequence_commands",
        "check_sequence",
        "Validate a sequence folder and summarise its cameras and frames.",
    ),
    "triangulate-keypoints": (
        "mvpose_cli.keypoints_command",
        "triangulate_keypoints_command",
        "Baseline: triangulate per-camera 2D keypoint detections (OpenPose JSON) into a results folder.",
    ),
}


class LazyGroup(click.Group):
    """A click group whose sub-commands are imported only when they run."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[cmd_name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mvpose")
def cli() -> None:
    """Markerless 3D upper-body pose from a few calibrated cameras, on a CPU.

    Implements Hofmann & Gavrila, "Multi-view 3D Human Pose Estimation in
    Complex Environment" (IJCV 2012). Run `mvpose COMMAND --help` for the
    options of each command.
    """
    import warnings

    def _show(message, category, filename, lineno, file=None, line=None):
        # The library warns for the user (e.g. a video size that differs from the calibration): one clean line.
        click.echo(f"warning: {message}", err=True)

    warnings.showwarning = _show
