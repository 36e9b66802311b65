"""Mutation testing of chosen modules against chosen tests (mutmut 3), in a scratch copy.

mutmut 3 mutates every file under ``paths_to_mutate`` and copies ``also_copy`` after it, so
the only way to mutate one module of a package is to list the package and exclude every
other file (``do_not_mutate``). This script writes that config into a copy of the checkout
(the checkout itself is never touched), runs ``mutmut run`` and prints the survivors.

    python3 scripts/mutation.py --module robots/ur/safety.py --tests tests/test_ur_safety_modes.py

mutmut mutates functions only; the supervisor's declared table is data. ``--fsm-table`` mutates
it edge by edge instead (each (state, outcome) sent to FAULT, DONE or RECOVER in turn, where it
was not already) and runs the tests once per mutant:

    python3 scripts/mutation.py --fsm-table --tests tests/test_fsm.py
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
# mutmut maps tests to functions in one stats run and reuses that map: a random order would not change
# a mutant's verdict, but a fixed one makes a rerun comparable (pytest-randomly, where installed, is off)
FIXED_ORDER = "-p no:randomly"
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


def _copy(where: Path) -> None:
    for name in COPY:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, where / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(source, where / name)


def _scratch(modules: list[str], tests: list[str], where: Path) -> Path:
    _copy(where)
    pyproject = where / "pyproject.toml"
    text = pyproject.read_text(encoding="utf-8")
    if "[tool.mutmut]" in text:
        raise SystemExit(f"{pyproject}: already has a [tool.mutmut] table")
    pyproject.write_text(text + _config(modules, tests), encoding="utf-8")
    return where


TABLE_HOOK = """

# scripts/mutation.py --fsm-table: one edge of the table changed for this process
if __import__("os").environ.get("CELL_TABLE_MUTANT"):
    _s, _o, _n = __import__("os").environ["CELL_TABLE_MUTANT"].split(":")
    TABLE[State(_s)][Outcome(_o)] = State(_n)
"""


def _table_mutation(tests: list[str], where: Path) -> int:
    """Run ``tests`` once per mutant edge of the FSM table; print the survivors."""
    from cell.supervisor.states import TABLE

    _copy(where)
    states = where / "cell" / "supervisor" / "states.py"
    states.write_text(states.read_text(encoding="utf-8") + TABLE_HOOK, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(where), "OMP_NUM_THREADS": "1", "PYTEST_ADDOPTS": FIXED_ORDER}
    mutants = [
        f"{s.value}:{o.value}:{alt}"
        for s, row in TABLE.items()
        for o, n in row.items()
        for alt in ("FAULT", "DONE", "RECOVER")
        if alt != n.value
    ]
    survived = []
    for k, mutant in enumerate(mutants, 1):
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
        run = subprocess.run(cmd, cwd=where, env={**env, "CELL_TABLE_MUTANT": mutant}, capture_output=True)
        if run.returncode == 0:
            survived.append(mutant)
        print(f"{k}/{len(mutants)} {mutant}: {'survived' if run.returncode == 0 else 'killed'}", flush=True)
    print(f"{len(mutants) - len(survived)} of {len(mutants)} table mutants killed; survivors: {survived or 'none'}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--module", action="append", default=[], help="file to mutate (repeatable)")
    parser.add_argument("--fsm-table", action="store_true", help="mutate the supervisor's table, edge by edge")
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
    if args.fsm_table:
        return _table_mutation(list(args.tests), where)
    if not args.module:
        raise SystemExit("give --module FILE (or --fsm-table)")
    _scratch(list(args.module), list(args.tests), where)
    # no PYTHONPATH: mutmut puts mutants/ first itself, and a path that does not exist yet at start-up is
    # cached by importlib as "nothing here", which would let the editable install's originals win
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    env["OMP_NUM_THREADS"] = "1"
    env["PYTEST_ADDOPTS"] = FIXED_ORDER
    run = subprocess.run([*MUTMUT, "run", "--max-children", str(args.jobs)], cwd=where, env=env)
    subprocess.run([*MUTMUT, "results"], cwd=where, env=env)
    print(f"scratch copy: {where} (mutmut show NAME there for a survivor's diff)")
    return run.returncode


if __name__ == "__main__":
    raise SystemExit(main())
