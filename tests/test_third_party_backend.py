"""The example third-party backend package, installed for real, is found and loaded by name."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "third_party_backend"


@pytest.fixture(scope="module")
def site_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """pip-installs a copy of the example (the build writes egg-info next to its sources)."""
    root = tmp_path_factory.mktemp("third_party")
    src = root / "src"
    shutil.copytree(EXAMPLE, src)
    target = root / "site"
    out = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--disable-pip-version-check", "--no-index", "--target", str(target), str(src)],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert list(target.glob("cell_dummy_backend-0.1.0.dist-info"))
    return target


def _run(site: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=120, env=env, cwd=site)


PROBE = """
import json
import numpy as np
from cell.config import load_config
from robots.types import JointTrajectory
from robots.registry import installed_backends, load_backend, make_cell
rows = {b.name: [b.package, b.version, b.target] for b in installed_backends()}
cell = make_cell(load_config(None, ["backend=dummy_cell"]))
q0 = cell.arm.joint_positions()
t = np.linspace(0, 1, 11)
traj = JointTrajectory(t, q0 + np.outer(t, np.full(6, 0.1)), np.full((11, 6), 0.1))
res = cell.arm.execute(traj)
grip = cell.gripper.close()
frame = cell.camera.capture()
print(json.dumps({"rows": rows, "name": cell.backend_name, "final": res.final_positions.tolist(),
                  "clock": cell.clock.now(), "held": grip.object_detected, "depth": frame.depth.shape}))
"""


def test_installed_example_is_listed_and_loads_by_name(site_dir: Path) -> None:
    out = _run(site_dir, "-c", PROBE)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["rows"]["dummy_cell"] == ["cell-dummy-backend", "0.1.0", "cell_dummy_backend:make_backend"]
    assert "pybullet" in got["rows"]  # the project's own backend is still there
    assert got["name"] == "dummy_cell" and got["held"] is False and got["clock"] == pytest.approx(1.0)
    assert got["depth"] == [48, 64]


def test_cell_backends_lists_the_example(site_dir: Path) -> None:
    out = _run(site_dir, "-c", "from cell.cli import main; main()", "backends")
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("dummy_cell"))
    assert "cell-dummy-backend 0.1.0" in line and "cell_dummy_backend:make_backend" in line


def test_cell_run_loads_the_example_by_name(site_dir: Path, tmp_path: Path) -> None:
    """`cell run` on a world-less backend is a hardware run: after loading the backend by name
    (which is what is checked here) its start checks refuse the simulated cell's defaults with
    clear lines naming the fields, before anything moves."""
    out = _run(site_dir, "-c", "from cell.cli import main; main()", "run", "--no-rerun", "--rounds", "1",
               "--out", str(tmp_path / "run"), "--backend", "dummy_cell")  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert "cannot run on the cell" in out.stderr and "robot.home = (0.525" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.slow
def test_hal_contract_suite_passes_on_the_installed_example(site_dir: Path) -> None:
    suite = REPO / "tests" / "contract"
    if not (suite / "test_hal_contract.py").is_file():
        pytest.skip("the HAL contract suite is not present")
    env = dict(os.environ, CELL_CONTRACT_BACKENDS="dummy_cell")
    env["PYTHONPATH"] = os.pathsep.join([str(site_dir), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", str(suite)],
        capture_output=True, text=True, timeout=300, env=env, cwd=REPO,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "[dummy_cell]" in out.stdout and " passed" in out.stdout and "failed" not in out.stdout


def test_not_visible_without_the_install_dir() -> None:
    out = subprocess.run(
        [sys.executable, "-c", "from cell.cli import main; main()", "backends"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0 and "dummy_cell" not in out.stdout


def test_broken_plugin_is_named(tmp_path: Path) -> None:
    """A plug-in whose module fails to import gives a clear error naming it, not a traceback."""
    dist = tmp_path / "broken_backend-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-backend\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[cell.backends]\nbroken = no_such_module_xyz:make_backend\n")
    probe = "from robots.registry import load_backend\nload_backend('broken')"
    out = _run(tmp_path, "-c", probe)
    assert out.returncode != 0 and "backend 'broken' (no_such_module_xyz:make_backend) failed to load" in out.stderr


OWN_SETTINGS = """
import json, sys
from cell.config import load_config
from robots.registry import make_cell
try:
    cell = make_cell(load_config(None, ["backend=dummy_cell"] + sys.argv[1:]))
except Exception as exc:
    print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}))
else:
    g = cell.gripper.close()
    print(json.dumps({"width": g.width, "held": g.object_detected}))
"""


def test_a_plugin_reads_its_own_settings_table(site_dir: Path) -> None:
    """Before: the config's sections were fixed, so a lab's backend had to read its settings from
    a file of its own. Now ``[backend_settings.NAME]`` is its table (free-form: it checks it)."""

    def probe(*sets: str) -> dict:
        out = _run(site_dir, "-c", OWN_SETTINGS, *sets)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout.strip().splitlines()[-1])

    assert probe() == {"width": 0.0, "held": False}  # empty jaws without the setting
    assert probe("backend_settings.dummy_cell.object_width=0.04") == {"width": 0.04, "held": True}
    bad = probe("backend_settings.dummy_cell.object_widht=0.04")["error"]
    assert "dummy_cell" in bad and "object_widht" in bad, bad  # the backend names its own typo
    bad = probe("backend_settings.dummy_cell.object_width=true")["error"]
    assert "object_width = True" in bad, bad


def test_the_settings_tables_round_trip_and_stay_out_of_the_projects_sections() -> None:
    import tomllib

    from cell.config import CellConfig, ConfigError, config_to_toml, load_config

    cfg = load_config(overrides=['backend_settings.mylab.host="10.0.0.2"', "backend_settings.mylab.port=5000"])
    assert cfg.settings_of("mylab") == {"host": "10.0.0.2", "port": 5000} and cfg.settings_of("other") == {}
    again = CellConfig.model_validate(tomllib.loads(config_to_toml(cfg)))  # a run folder's config.toml
    assert again.backend_settings == cfg.backend_settings
    with pytest.raises(ConfigError, match="backend_settingz"):
        load_config(overrides=["backend_settingz.mylab.host=1"])
    with pytest.raises(ConfigError, match="backend_settings.mylab = 3"):
        load_config(overrides=["backend_settings.mylab=3"])
