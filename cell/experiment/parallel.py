"""`cell run --workers N [--executor local|ray]`: the rounds of a run as ``cell.executor`` units.

A unit is one round: (config incl. protocol and scorer, round index r, scene seed). Round r uses
the scene seed ``scene.seed + r``, as the in-process loop (``episode.run_rounds``) does, so the
seed depends only on the run seed and r, never on the worker. Each unit builds a fresh cell and
world in its worker, runs its one round through ``inprocess.run_one`` into a private temporary run
folder, and returns that folder's rows (and execution files) relabelled to round r. The parent
appends them to the run folder in round order (each flushed as it lands; one that must wait for a
lower round waits on disk, in the folder's spool: ``cell.experiment.spool``), records retries in
``retries.jsonl`` and recomputes summary.json from the rows, so each round counts once whatever
the number of tries.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from cell.config import CellConfig
from cell.errors import UserError
from cell.experiment import spool
from cell.experiment.recording_merge import RECORDINGS, merge_round_recordings
from cell.experiment.runfolder import RECORDING, TRANSITIONS, RunFolder, load_run, read_jsonl

RETRIES = "retries.jsonl"


def round_key(r: int) -> str:
    return f"round-{r:05d}"


def round_config(config: CellConfig, r: int) -> CellConfig:
    """The config of round r alone: one round whose scene seed is ``scene.seed + r``."""
    scene: dict[str, Any] = {"seed": config.scene.seed + r}
    names = config.scene.object_names or []
    if config.scene.protocol == "single" and len(names) > 1:
        # SimScene takes the listed objects in turn, one per round: round r gets name r mod n
        scene["object_names"] = [names[r % len(names)]]
    return config.model_copy(
        update={
            "scene": config.scene.model_copy(update=scene),
            "supervisor": config.supervisor.model_copy(update={"rounds": 1}),
        }
    )


def _relabel(row: dict[str, Any], r: int) -> dict[str, Any]:
    """A row of a unit's one-round folder as round ``r`` of the run: its round index, the round
    index of the transitions it carries, its execution file name."""
    row = dict(row)
    if "round_index" in row:
        row["round_index"] = r
    if isinstance(row.get("transitions"), list):
        row["transitions"] = [{**t, "round_index": r} if isinstance(t, dict) else t for t in row["transitions"]]
    extra = row.get("extra")
    if isinstance(extra, dict) and isinstance(extra.get("execution_file"), str):
        row["extra"] = {**extra, "execution_file": _exec_name(extra["execution_file"], r)}
    return row


def _exec_name(name: str, r: int) -> str:
    # executions/rNNN_aMMM.npz: relabelled to round r (a unit's run folder may call its one round 0)
    m = re.fullmatch(r"(.*/)r\d{3}_(a\d{3}\.npz)", name)
    return f"{m.group(1)}r{r:03d}_{m.group(2)}" if m else name


TMP_PREFIX = "cell-round-"  # a unit's private run folder: cell-round-<pid>-<random>


def sweep_stale_round_dirs(root: Path | None = None) -> list[Path]:
    """Remove the private folders that units killed with their worker left behind (the worker's
    pid, in the name, no longer runs); returns what was removed."""
    removed = []
    for d in Path(root or tempfile.gettempdir()).glob(f"{TMP_PREFIX}*"):
        pid = d.name[len(TMP_PREFIX) :].split("-", 1)[0]
        if d.is_dir() and pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def round_task(config_json: str, round_index: int, rerun: bool) -> dict[str, Any]:
    """Run round ``round_index`` of the run in this worker; return its rows and files."""
    from cell.executor.probe import die_if_asked
    from cell.experiment.inprocess import run_one

    sweep_stale_round_dirs()
    die_if_asked(round_key(round_index))
    t0, cpu0 = time.perf_counter(), time.process_time()
    cfg = round_config(CellConfig.model_validate_json(config_json), round_index)
    with tempfile.TemporaryDirectory(prefix=f"{TMP_PREFIX}{os.getpid()}-") as tmp:
        run = Path(tmp) / "run"
        run_one(cfg, run, rerun=rerun, progress=False, allow_hardware=False, first_round=round_index)
        attempts, rounds, warnings = load_run(run)
        transitions, _ = read_jsonl(run / TRANSITIONS)
        files = {}
        for p in sorted((run / "executions").glob("*.npz")):
            files[_exec_name(f"executions/{p.name}", round_index)] = p.read_bytes()
        if (run / RECORDING).is_file():
            files[f"{RECORDINGS}/{round_key(round_index)}.rrd"] = (run / RECORDING).read_bytes()
    if len(rounds) != 1:
        raise RuntimeError(f"round {round_index}: expected one round row, got {len(rounds)}")
    return {
        "round": _relabel(rounds[0], round_index),
        "attempts": [_relabel(a, round_index) for a in attempts],
        "transitions": [_relabel(t, round_index) for t in transitions],
        "files": files,
        "warnings": warnings,
        "worker": f"pid{os.getpid()}",
        "unit_s": round(time.perf_counter() - t0, 3),  # the whole unit: build the cell, run the round
        "unit_cpu_s": round(time.process_time() - cpu0, 3),  # its cost on a core of its own
    }


def _append_line(f: Any, row: dict[str, Any], fsync: bool = True) -> None:
    f.write(json.dumps(row, sort_keys=True) + "\n")
    f.flush()
    if fsync:
        os.fsync(f.fileno())


SUMMARY_EVERY_S = 5.0  # s between intermediate summaries of a --workers run


class _OrderedWriter:
    """Writes finished rounds to the run folder in round order, each as soon as its turn comes; a
    round that must wait for a lower one waits on disk (``cell.experiment.spool``), not in memory:
    a kill loses no finished round, and a slow round holds back no memory however many finish."""

    def __init__(
        self,
        folder: RunFolder,
        scorer: str,
        on_round: Any,
        done: frozenset[int] = frozenset(),
        spooled: frozenset[int] = frozenset(),
    ) -> None:
        self.folder, self.scorer, self.on_round = folder, scorer, on_round
        self.spooled: set[int] = set(spooled)  # rounds waiting in the folder's spool (indices only)
        self.written: set[int] = set(done)  # rounds already in the folder (a resumed run)
        self.next = 0
        self._summary_at, self._summary_cost = -math.inf, 0.0
        self._drain()  # a resumed run's spooled rounds whose turn has come

    def add(self, r: int, value: dict[str, Any]) -> None:
        if r in self.written or r in self.spooled:
            return  # never count a round twice
        lines = self._render(value)
        if r == self.next:
            self._write(r, lines, partial(_place_bytes, files=value["files"]))
        else:
            spool.put(self.folder.path, r, lines, value["files"])
            self.spooled.add(r)
        if self.on_round is not None:
            self.on_round(value)
        self._drain()

    def _drain(self) -> None:
        while True:
            while self.next in self.written:
                self.next += 1
            r = self.next
            if r not in self.spooled:
                return
            files = spool.files_of(self.folder.path, r)
            self._write(r, spool.lines_of(self.folder.path, r), partial(_place_copies, files=files))
            spool.drop(self.folder.path, r)  # after its rows: a kill before this leaves a stale entry, not a lost round
            self.spooled.discard(r)

    def _render(self, v: dict[str, Any]) -> dict[str, str]:
        """The round's rows as the lines the folder's files get (rendered once: the same bytes
        whether the round is written at once or spooled first)."""
        return {
            "transitions": "".join(json.dumps(t, sort_keys=True) + "\n" for t in v["transitions"]),
            "attempts": "".join(json.dumps(a, sort_keys=True) + "\n" for a in v["attempts"]),
            "round": self.folder.round_line(v["round"]),
        }

    def _write(self, r: int, lines: dict[str, str], place_files: Callable[[Path], None]) -> None:
        place_files(self.folder.path)
        self.folder.append_rendered(lines["transitions"], lines["attempts"], lines["round"])
        self.written.add(r)
        self._maybe_summary()

    def _maybe_summary(self) -> None:
        from cell.experiment.metrics import summarize_run

        # summary.json is recomputed from every row: after every round that is quadratic in the run
        # (25 min of the parent's time over 2,000 rounds, the workers idle meanwhile). It is kept at
        # most 10% of the parent's time (the rows are the record; the last summary is written at the end)
        now = time.monotonic()
        if now - self._summary_at >= max(SUMMARY_EVERY_S, 10.0 * self._summary_cost):
            summary = summarize_run(self.folder.path)
            summary["scorer"] = self.scorer
            self.folder.write_summary(summary)
            self._summary_at, self._summary_cost = time.monotonic(), time.monotonic() - now


def _place(folder: Path, name: str, write: Callable[[Path], object]) -> None:
    """One file of a round into the folder: written beside its place, then renamed (whole or absent)."""
    target = folder / name
    target.parent.mkdir(exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    write(tmp)
    os.replace(tmp, target)


def _place_bytes(folder: Path, files: dict[str, bytes]) -> None:
    for name, data in files.items():
        _place(folder, name, partial(Path.write_bytes, data=data))


def _place_copies(folder: Path, files: list[tuple[str, Path]]) -> None:
    """Copied, not moved: the spool keeps them until the round's rows are in (a resume may need them)."""
    for name, src in files:
        _place(folder, name, partial(shutil.copyfile, src))


def _mean_max(xs: list[float]) -> dict[str, float] | None:
    return {"mean": sum(xs) / len(xs), "max": max(xs), "n": len(xs)} if xs else None


def _check_executor_options(
    config: CellConfig, executor: str | None, address: str | None, workers: int, threads_per_worker: int | None
) -> str:
    """The executor kind, after refusing what cannot work (before the run folder exists)."""
    from cell.executor import ExecutorError
    from cell.executor.base import thread_budget

    if config.sim.gui:
        raise UserError("--gui shows one world; it cannot be used with --workers/--executor")
    kind = executor or "local"
    if kind not in ("local", "ray"):
        raise UserError(f"--executor {kind!r}: expected local or ray")
    if address is not None and kind != "ray":
        raise UserError("--address names a Ray cluster: use it with --executor ray")
    if kind == "local":  # refuse oversubscription
        try:
            thread_budget(workers, threads_per_worker)
        except ExecutorError as exc:
            raise UserError(str(exc)) from None
    return kind


class _Collector:
    """Receives the executor's results and retries: writes rounds in order, keeps the progress bar
    and the per-unit costs, logs retries to retries.jsonl."""

    def __init__(self, folder: RunFolder, scorer: str, bar: Any, done: frozenset[int], spooled: frozenset[int]) -> None:
        self.folder, self.bar = folder, bar
        self.tally = {"attempts": 0, "successes": 0}
        self.writer = _OrderedWriter(folder, scorer, self._on_round, done, spooled)
        self.unit_s: list[float] = []
        self.unit_cpu_s: list[float] = []
        self.retries: list[dict[str, Any]] = []

    def _on_round(self, v: dict[str, Any]) -> None:
        self.tally["attempts"] += int(v["round"]["attempts"])
        self.tally["successes"] += int(v["round"]["successes"])
        self.bar.update(1)
        if self.tally["attempts"]:
            self.bar.set_postfix(
                attempts=self.tally["attempts"], gsr=f"{self.tally['successes'] / self.tally['attempts']:.2f}"
            )

    def on_result(self, res: Any) -> None:
        self.unit_s.append(float(res.value["unit_s"]))
        self.unit_cpu_s.append(float(res.value["unit_cpu_s"]))
        self.writer.add(int(res.key.rsplit("-", 1)[1]), res.value)

    def on_retry(self, key: str, attempt: int, reason: str) -> None:
        row = {
            "unit": key,
            "round_index": int(key.rsplit("-", 1)[1]),
            "failed_attempt": attempt,
            "reason": reason,
            "time": _dt.datetime.now(_dt.UTC).isoformat(),
        }
        self.retries.append(row)
        with open(self.folder.path / RETRIES, "a", encoding="utf-8") as f:
            _append_line(f, row)


def run_parallel(
    config: CellConfig,
    out: Path,
    *,
    workers: int,
    executor: str | None = None,
    address: str | None = None,
    rerun: bool = True,
    progress: bool = True,
    threads_per_worker: int | None = None,
    done: frozenset[int] | None = None,
    on_start: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """All rounds of one config as executor units into run folder ``out``; returns the summary.
    ``done``: a resumed run (``cell.experiment.resume``): these rounds are in the folder already,
    only the others run; ``on_start``: called once the folder is open (a resume's log row)."""
    from tqdm import tqdm

    from cell.executor import ExecutorError, WorkUnit, make_executor
    from cell.experiment.metrics import summarize_run
    from cell.scoring.scorers import engine_description

    kind = _check_executor_options(config, executor, address, workers, threads_per_worker)
    folder = RunFolder(out, config, resume=done is not None)
    done = done or frozenset()
    try:
        if on_start is not None:
            on_start()
        # rounds a killed parent left finished in the spool: taken in, not run again (read under the lock)
        spooled = spool.scan(out, done)
    except BaseException:
        folder.close()
        raise
    n = config.supervisor.rounds
    scorer = config.scoring.scorer
    rerun = rerun and config.supervisor.rerun.enabled
    cfg_json = config.model_dump_json()
    units = (  # drawn lazily by the executor: a long run never lists its rounds up front
        WorkUnit(
            round_key(r),
            "cell.experiment.parallel:round_task",
            {"config_json": cfg_json, "round_index": r, "rerun": rerun},
        )
        for r in range(n)
        if r not in done and r not in spooled
    )
    finished = len(done | spooled)
    bar = tqdm(total=n, initial=finished, desc=f"{scorer} x{workers}", unit="round", disable=not progress, leave=False)
    try:
        got = _Collector(folder, scorer, bar, done, spooled)
        if finished < n:  # a resumed run may have none left
            with make_executor(kind, workers=workers, threads_per_worker=threads_per_worker, address=address) as ex:
                ex.run(units, on_result=got.on_result, on_retry=got.on_retry)
    except ExecutorError as exc:
        folder.close()
        raise UserError(f"{out}: {exc}") from None
    except BaseException:
        folder.close()
        raise
    finally:
        bar.close()
    try:  # still holding the lock taken at the start: a second writer got in between (a resume ran)
        spool.remove_if_empty(out)  # every round is in (a stopped run keeps what waits there)
        summary = summarize_run(out)
        summary.update(
            scorer=scorer,
            run_folder=str(out),
            executor=kind,
            workers=workers,
            retries=len(got.retries),
            unit_wall_s=_mean_max(got.unit_s),  # per round in its worker, cell construction included
            unit_cpu_s=_mean_max(got.unit_cpu_s),
            rrd_bytes=None,
            rrd_bytes_static=None,
            rrd_bytes_per_attempt=None,
            scoring_engine=engine_description(config.scoring),
        )
        if rerun:  # one file per run: the units' per-round recordings merged into run.rrd
            summary.update(merge_round_recordings(out))
        folder.write_summary(summary)
    finally:
        folder.close()
    return summary
