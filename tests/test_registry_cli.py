from __future__ import annotations

import subprocess
import sys

import pytest

from robots.errors import BackendNotFoundError
from robots.registry import installed_backends, load_backend


def test_pybullet_backend_is_registered() -> None:
    names = [b.name for b in installed_backends()]
    assert "pybullet" in names


def test_unknown_backend_names_the_installed_ones() -> None:
    with pytest.raises(BackendNotFoundError) as err:
        load_backend("no-such-robot")
    assert "no-such-robot" in str(err.value) and "pybullet" in str(err.value)


def _cell(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "from cell.cli import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_help_lists_subcommands() -> None:
    out = _cell("--help")
    assert out.returncode == 0, out.stderr
    for cmd in ("backends", "config", "bench"):
        assert cmd in out.stdout


def test_cli_bad_override_is_one_clear_line() -> None:
    out = _cell("config", "--set", "scene.objects=99")
    assert out.returncode == 2
    assert "scene.objects = 99" in out.stderr
    assert "Traceback" not in out.stderr


def test_cli_unknown_benchmark() -> None:
    out = _cell("bench", "warp-drive")
    assert out.returncode == 2 and "unknown benchmark" in out.stderr


def test_cli_usage_errors_are_one_message_not_a_traceback() -> None:
    out = _cell("bench")
    assert out.returncode == 2 and "Missing" in out.stderr and "Traceback" not in out.stderr
    out = _cell("no-such-command")
    assert out.returncode == 2 and "Traceback" not in out.stderr
