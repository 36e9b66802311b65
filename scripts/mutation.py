"""Mutation testing of chosen modules against chosen tests (mutmut 3), in a scratch copy.

mutmut 3 mutates every file under ``paths_to_mutate`` and copies ``also_copy`` after it, so
the only way to mutate one module of a package is to list the package and exclude every
other file (``do_not_mutate``). This script writes that config into a copy of the checkout
(the checkout itself is never touched), runs ``mutmut run`` and prints the survivors.

    python3 scripts/mutation.py --module robots/ur/safety.py --tests tests/test_ur_safety_modes.py
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cell", "robots", "behaviours")
COPY = (*PACKAGES, "tests", "examples", "pyproject.toml")
# not ``python -m mutmut``: the trampolines import mutmut.__main__, which would then run a second time
MUTMUT = (sys.executable, "-c", "from mutmut.__main__ import cli; cli()")


def _toml_list(items: list[str]) -> str:
    return "[" + ", ".join(f'"{item}"' for item in items) + "]"


def _config(modules: list[str], tests: list[str]) -> str:
    others = sorted(
        str(path.relative_to(ROOT))
        for package in PACKAGES
        for path in (ROOT / package).rglob("*.py")
        if str(path.relative_to(ROOT)) not in modules
    )
    return (
        "\n[tool.mutmut]\n"
        f"paths_to_mutate = {_toml_list(list(PACKAGES))}\n"
        f"do_not_mutate = {_toml_list(others)}\n"
        f"tests_dir = {_toml_list(tests)}\n"
    )


def _scratch(modules: list[str], tests: list[str], where: Path) -> Path:
    for name in COPY:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, where / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(source, where / name)
    pyproject = where / "pyproject.toml"
    text = pyproject.read_text(encoding="utf-8")
    if "[tool.mutmut]" in text:
        raise SystemExit(f"{pyproject}: already has a [tool.mutmut] table")
    pyproject.write_text(text + _config(modules, tests), encoding="utf-8")
    return where


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--module", action="append", required=True, help="file to mutate (repeatable)")
    parser.add_argument("--tests", action="append", required=True, help="test file that guards it (repeatable)")
    parser.add_argument("--keep", type=Path, help="scratch folder to use and keep (default: a temporary one)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    for path in (*args.module, *args.tests):
        if not (ROOT / path).is_file():
            raise SystemExit(f"{path}: no such file under {ROOT}")
    where = args.keep or Path(tempfile.mkdtemp(prefix="cell-mutation-"))
    if args.keep and where.exists() and any(where.iterdir()):
        raise SystemExit(f"{where}: not empty")
    where.mkdir(parents=True, exist_ok=True)
    _scratch(list(args.module), list(args.tests), where)
    # no PYTHONPATH: mutmut puts mutants/ first itself, and a path that does not exist yet at start-up is
    # cached by importlib as "nothing here", which would let the editable install's originals win
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    env["OMP_NUM_THREADS"] = "1"
    run = subprocess.run([*MUTMUT, "run", "--max-children", str(args.jobs)], cwd=where, env=env)
    subprocess.run([*MUTMUT, "results"], cwd=where, env=env)
    print(f"scratch copy: {where} (mutmut show NAME there for a survivor's diff)")
    return run.returncode


if __name__ == "__main__":
    raise SystemExit(main())
