import os
import subprocess
import sys
import time
from pathlib import Path

from click.testing import CliRunner
from mvpose_cli.main import COMMANDS, cli

from mvpose import __version__

MVPOSE = Path(sys.executable).with_name("mvpose")


def test_version_answers_fast_without_compiling():
    # A fresh interpreter: proves that nothing heavy is imported or compiled at start-up.
    env = dict(os.environ, NUMBA_DEBUG_CACHE="0")
    start = time.perf_counter()
    out = subprocess.run([str(MVPOSE), "--version"], capture_output=True, text=True, env=env, check=True)
    elapsed = time.perf_counter() - start
    assert __version__ in out.stdout
    assert elapsed < 1.0, f"mvpose --version took {elapsed:.2f} s"


def test_help_answers_fast_and_lists_commands():
    start = time.perf_counter()
    out = subprocess.run([str(MVPOSE), "--help"], capture_output=True, text=True, check=True)
    assert time.perf_counter() - start < 1.0
    for name in COMMANDS:
        assert name in out.stdout


def test_every_listed_command_has_working_help():
    runner = CliRunner()
    for name in COMMANDS:
        result = runner.invoke(cli, [name, "--help"])
        assert result.exit_code == 0, result.output
        assert "Usage:" in result.output


def test_unknown_command_is_a_usage_error():
    result = CliRunner().invoke(cli, ["no-such-command"])
    assert result.exit_code == 2
    assert "No such command" in result.output


def test_the_command_turns_off_numpys_huge_page_requests():
    """Importing the CLI before numpy sets NUMPY_MADVISE_HUGEPAGE=0 (unless the environment says otherwise)."""
    import os
    import subprocess
    import sys

    probe = "import mvpose_cli, numpy as np; print(np._core.multiarray._set_madvise_hugepage(True))"
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    env["NUMPY_MADVISE_HUGEPAGE"] = "1"
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
