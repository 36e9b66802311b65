"""Training of PointNetGPD and the GPD baselines (paper Sec. IV-B, Fig. 4).

Adam + cross-entropy, zero-mean Gaussian initialisation, the paper's random-offset augmentation,
a StepLR schedule built once (so the rate really decays; the official script rebuilds its
optimizer every epoch). Every epoch writes a checkpoint (resume continues from it), the best
test-accuracy epoch as a weights file, ``history.csv`` and ``accuracy.png``.
Randomness per epoch derives from (seed, epoch), so a resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import os
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from cell.errors import UserError
from cell.scoring.pointnet import count_parameters, gaussian_init
from cell.scoring.weights import MODEL_KINDS, build_model, save_weights
from cell.training.data import load_split, select_points
from cell.training.metrics import accuracy_metrics, predict
from robots.fileio import write_text_atomic

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
BEST = "best.pt"
HISTORY = "history.csv"
PLOT = "accuracy.png"


@dataclass
class TrainOptions:
    dataset: str
    out: str
    classes: int = 2
    points: int = 1000
    epochs: int = 200
    model: str = "pointnetgpd"
    dropout: bool = False
    views: str = "all"
    batch_size: int = 64
    lr: float = 0.005
    lr_step: int = 0  # epochs between decays; 0 = 30/200 of the run, as in the paper's schedule
    lr_gamma: float = 0.5
    augment: bool = True
    max_offset: float = 0.01
    seed: int = 0
    threads: int = 1
    max_train: int | None = None  # cap on training rows (quick runs)
    max_test: int | None = None  # cap on the test rows scored each epoch (`cell evaluate` scores all)
    progress: bool = True
    engine: str = "fast"  # fast (cell/training/fast.py) | reference (the conv1d module, fp32: today's step)
    precision: str = "auto"  # auto | fp32 | bf16 (fast PointNet step only; auto = bf16 where the CPU has it)
    prefetch: int = 2  # batches prepared ahead in a background thread (0 = inline)
    init: str | None = None  # a weights file to start from (fine-tuning) instead of the Gaussian init
    extra: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        if self.classes not in (2, 3):
            raise UserError(f"--classes must be 2 or 3, got {self.classes}")
        if self.model not in MODEL_KINDS:
            raise UserError(f"--model must be one of {', '.join(MODEL_KINDS)}, got {self.model!r}")
        if self.points < 8:
            raise UserError(f"--points must be at least 8, got {self.points}")
        if self.epochs < 1:
            raise UserError(f"--epochs must be at least 1, got {self.epochs}")
        if self.batch_size < 2:
            raise UserError("--batch-size must be at least 2 (BatchNorm)")
        if self.views not in ("single", "full", "all"):
            raise UserError(f"--views must be single, full or all, got {self.views!r}")
        if self.engine not in ("fast", "reference"):
            raise UserError(f"--engine must be fast or reference, got {self.engine!r}")
        if not (math.isfinite(self.lr) and self.lr >= 0.0):  # 0 is allowed: an --init evaluated as it is
            raise UserError(f"--lr must be a finite number >= 0, got {self.lr}")
        if self.lr_step < 0:
            raise UserError(f"--lr-step must be >= 0 (0 = 15% of the run), got {self.lr_step}")
        for name, cap in (("--max-train", self.max_train), ("--max-test", self.max_test)):
            if cap is not None and cap < 1:
                raise UserError(f"{name} must be at least 1 (leave it out for every row), got {cap}")
        if self.threads < 1:
            raise UserError(f"--threads must be at least 1, got {self.threads}")
        if self.seed < 0:
            raise UserError(f"--seed must be >= 0, got {self.seed}")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise UserError(f"--precision must be auto, fp32 or bf16, got {self.precision!r}")
        if self.precision == "bf16" and (self.engine == "reference" or not self.model.startswith("pointnet")):
            raise UserError("--precision bf16 needs --engine fast and a PointNet model (the reference is fp32)")

    def resolved_precision(self) -> str:
        """What the run computes in: ``auto`` is bf16 on a CPU with bf16 units for the fast PointNet
        step, fp32 otherwise."""
        if self.engine == "reference" or not self.model.startswith("pointnet"):
            return "fp32"
        from cell.training.fast import resolve_precision

        return resolve_precision(self.precision)

    @property
    def step(self) -> int:
        return self.lr_step if self.lr_step > 0 else max(1, round(self.epochs * 30 / 200))


# Options that must match for a resume to continue the same run.
_RESUME_KEYS = (
    "classes",
    "points",
    "model",
    "dropout",
    "views",
    "batch_size",
    "lr",
    "seed",
    "augment",
    "max_train",  # the training subset is drawn from these two: another cap is another dataset
    "max_test",
    "init",
)


def _torch_save_atomic(obj: Any, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_history(out: Path, history: list[dict[str, float]]) -> None:
    buf = io.StringIO()
    cols = ["epoch", "lr", "train_loss", "train_acc", "test_acc", "test_best_precision", "seconds"]
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    for row in history:
        w.writerow(row)
    write_text_atomic(out / HISTORY, buf.getvalue())


def write_plot(out: Path, history: list[dict[str, float]], title: str) -> None:
    """Train/test accuracy per epoch (the paper's Fig. 4), PNG via matplotlib's Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    ax.plot(ep, [100 * h["train_acc"] for h in history], label="train")
    ax.plot(ep, [100 * h["test_acc"] for h in history], label="test")
    ax.set_xlabel("epoch")
    ax.set_ylabel("accuracy (%)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(prefix=f".{PLOT}.", suffix=".png", dir=out)
    os.close(fd)
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, out / PLOT)


def _epoch_rng(seed: int, epoch: int) -> tuple[np.random.Generator, torch.Generator]:
    return np.random.default_rng([seed, epoch]), torch.Generator().manual_seed(seed * 100003 + epoch)


def train(opts: TrainOptions, resume: bool = True) -> dict[str, Any]:
    """Run (or continue) a training; returns a summary (best epoch, accuracies, paths)."""
    opts.check()
    out = Path(opts.out)
    torch.set_num_threads(opts.threads)
    torch.manual_seed(opts.seed)
    precision = opts.resolved_precision()
    train_set, test_set = _load_sets(opts)
    if len(test_set) == 0:
        log.warning("%s has no test rows: best.pt will be the last epoch's, its accuracy NaN", opts.dataset)
    data_key = dataset_key(opts.dataset, len(train_set), len(test_set))
    out.mkdir(parents=True, exist_ok=True)  # after the dataset is read: a bad one leaves no folder
    model = build_model(opts.model, opts.classes, opts.dropout)
    gaussian_init(model, opts.seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=opts.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=opts.step, gamma=opts.lr_gamma)
    history: list[dict[str, float]] = []
    best: dict[str, Any] = {"epoch": 0, "test_acc": -1.0}
    start = 0
    ckpt_path = out / CHECKPOINT
    if resume and not ckpt_path.is_file():
        _refuse_to_overwrite(out)
    if resume and ckpt_path.is_file():
        history, best, start = _resume(ckpt_path, opts, model, optimizer, scheduler, data_key)
    elif opts.init is not None:
        _start_from(model, opts)
    n_params = count_parameters(model)
    meta_base = {
        "model": opts.model,
        "classes": opts.classes,
        "points": opts.points,
        "dropout": opts.dropout,
        "parameters": n_params,
        "views": opts.views,
        "thresholds": load_thresholds(opts.dataset),
        "dataset": str(opts.dataset),
        "seed": opts.seed,
        "engine": opts.engine,
        "precision": precision,
        "init": opts.init,
    }
    for epoch in range(start + 1, opts.epochs + 1):
        t0 = time.time()
        lr = optimizer.param_groups[0]["lr"]
        loss, acc = _train_epoch(model, optimizer, train_set, opts, epoch, precision)
        if not math.isfinite(loss):  # diverged: nothing of this epoch is saved, the last checkpoint stays
            raise UserError(f"training diverged in epoch {epoch} (loss {loss}); try a lower --lr than {opts.lr}")
        scheduler.step()
        m = _test_metrics(model, test_set, opts)
        row = {
            "epoch": epoch,
            "lr": lr,
            "train_loss": loss,
            "train_acc": acc,
            "test_acc": float(m["accuracy"]),
            "test_best_precision": float(m["best_class_precision"]),
            "seconds": time.time() - t0,
        }
        history.append(row)
        if not (row["test_acc"] <= best["test_acc"]):  # also true for NaN with no test split
            best = {"epoch": epoch, "test_acc": row["test_acc"], "test_best_precision": row["test_best_precision"]}
            save_weights(out / BEST, model, {**meta_base, "epoch": epoch, "test_acc": row["test_acc"]})
        _checkpoint(ckpt_path, opts, model, optimizer, scheduler, history, best, epoch, data_key)
        write_history(out, history)
        write_plot(out, history, f"{opts.model} {opts.classes}-class, {opts.points} points")
        if opts.progress:
            print(
                f"epoch {epoch}: lr {lr:.2e} loss {row['train_loss']:.4f} train {row['train_acc']:.4f} "
                f"test {row['test_acc']:.4f} ({row['seconds']:.1f} s)",
                flush=True,
            )
    summary = {
        "options": asdict(opts),
        "seconds": sum(h["seconds"] for h in history),
        "parameters": n_params,
        "train_rows": len(train_set),
        "test_rows": len(test_set),
        "best": best,
        "epochs_done": len(history),
        "weights": str(out / BEST),
        "engine": opts.engine,
        "precision": precision,
    }
    write_text_atomic(out / "summary.json", json.dumps(_no_nan(summary), indent=1, allow_nan=False) + "\n")
    return summary


def _no_nan(value: Any) -> Any:
    """NaN (the accuracy of an empty test split) as null: strict JSON readers refuse a bare NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_no_nan(v) for v in value]
    return value


def _load_sets(opts: TrainOptions) -> tuple[Any, Any]:
    """The training and test rows (subsets when --max-train / --max-test), test crops at the
    model's point count."""
    train_set = load_split(opts.dataset, "train", opts.views, opts.classes)
    test_set = load_split(opts.dataset, "test", opts.views, opts.classes)
    if len(train_set) < opts.batch_size:
        raise UserError(f"dataset {opts.dataset}: {len(train_set)} training rows, fewer than one batch")
    if opts.max_train is not None and len(train_set) > opts.max_train:
        keep = np.random.default_rng(opts.seed).choice(len(train_set), opts.max_train, replace=False)
        train_set.crops, train_set.labels = train_set.crops[keep], train_set.labels[keep]
    if opts.max_test is not None and len(test_set) > opts.max_test:
        keep = np.random.default_rng(opts.seed + 2).choice(len(test_set), opts.max_test, replace=False)
        test_set.crops, test_set.labels = test_set.crops[keep], test_set.labels[keep]
    test_set.crops = select_points(test_set.crops, opts.points, opts.seed + 1)  # the full-size copy goes
    return train_set, test_set


def _start_from(model: nn.Module, opts: TrainOptions) -> None:
    """The parameters and BatchNorm statistics of the weights file ``opts.init`` (the same model
    kind and class count), for a run that fine-tunes it: the optimizer and schedule start fresh."""
    from cell.scoring.weights import WeightsError, load_weights

    try:
        net, _ = load_weights(opts.init, classes=opts.classes, model=opts.model)  # type: ignore[arg-type]
    except (WeightsError, OSError) as exc:
        raise UserError(f"--init {opts.init}: {exc}") from None
    model.load_state_dict(net.state_dict())


def dataset_key(dataset: str | Path, train_rows: int, test_rows: int) -> str:
    """What a resumed run must train on again: the content of the dataset's shards (their sha256
    in the manifest; the objects and splits where a manifest has none) and the row counts. Not
    the path: the same files moved or copied are the same dataset, a regenerated one with other
    bits is not."""
    from cell.dataset.store import read_manifest

    man = read_manifest(dataset)
    shards = man.get("shards") if isinstance(man.get("shards"), list) else []
    content = sorted((str(s.get("split")), str(s.get("sha256"))) for s in shards if isinstance(s, dict))
    if not content:
        objects = man.get("objects") if isinstance(man.get("objects"), list) else []
        content = sorted((str(o.get("name")), str(o.get("split"))) for o in objects if isinstance(o, dict))
    digest = hashlib.sha256(json.dumps(content).encode()).hexdigest()[:12]
    return f"{train_rows} train / {test_rows} test rows, content {digest}"


def _resume(
    ckpt_path: Path, opts: TrainOptions, model: nn.Module, optimizer: Any, scheduler: Any, data_key: str
) -> tuple:
    """Load a checkpoint into the model and optimizer; (history, best, last epoch)."""
    try:
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise UserError(f"checkpoint {ckpt_path} is corrupt ({type(exc).__name__}); delete it to restart") from None
    saved = ck["options"]
    diff = [k for k in _RESUME_KEYS if k in saved and saved[k] != getattr(opts, k)]
    if diff:
        raise UserError(
            f"checkpoint {ckpt_path} was written with other options ({', '.join(diff)}); "
            "use another --out folder or the same options"
        )
    if "dataset" in ck and ck["dataset"] != data_key:  # checkpoints before the key have none
        raise UserError(
            f"checkpoint {ckpt_path} was trained on another dataset ({ck['dataset']}) than {opts.dataset} "
            f"({data_key}); use another --out folder or that dataset"
        )
    _check_same_run(ckpt_path, ck, opts)
    model.load_state_dict(ck["model"])
    optimizer.load_state_dict(ck["optimizer"])
    scheduler.load_state_dict(ck["scheduler"])
    return list(ck["history"]), dict(ck["best"]), int(ck["epoch"])


def _check_same_run(ckpt_path: Path, ck: dict[str, Any], opts: TrainOptions) -> None:
    """The learning-rate schedule and the labels a checkpoint was trained with (checkpoints before
    these were recorded have neither): the scheduler's saved state kept the old step whatever
    --lr-step said, and a dataset relabelled with other thresholds has the same shards."""
    sched = ck.get("schedule")
    if isinstance(sched, dict) and (sched.get("step"), sched.get("gamma")) != (opts.step, opts.lr_gamma):
        raise UserError(
            f"checkpoint {ckpt_path} halves its learning rate every {sched.get('step')} epochs (x{sched.get('gamma')});"
            f" these options say every {opts.step} (x{opts.lr_gamma}): give --lr-step {sched.get('step')} to continue"
            " it (--epochs alone changes the default step), or another --out folder"
        )
    saved = ck.get("thresholds")
    now = load_thresholds(opts.dataset)
    if saved is not None and saved != now:
        raise UserError(
            f"checkpoint {ckpt_path} was trained on labels with thresholds {saved}; {opts.dataset} labels with {now}:"
            " use another --out folder or that dataset"
        )


def _refuse_to_overwrite(out: Path) -> None:
    """A folder with a trained model but no checkpoint to continue: a fresh run replaced its best.pt
    and history (hours of CPU) without a word."""
    held = [n for n in (BEST, HISTORY) if (out / n).exists()]
    if held:
        raise UserError(
            f"{out} holds {' and '.join(held)} of another run but no {CHECKPOINT} to continue: give another --out,"
            " or --restart to replace them"
        )


def _train_epoch(
    model: nn.Module, optimizer: Any, train_set: Any, opts: TrainOptions, epoch: int, precision: str = "fp32"
) -> tuple[float, float]:
    """One pass over the training rows in a seeded order; (mean loss, accuracy)."""
    from tqdm import tqdm

    from cell.training.loader import BatchLoader

    loss_fn = nn.CrossEntropyLoss()
    rng, tgen = _epoch_rng(opts.seed, epoch)
    torch.manual_seed(opts.seed * 100003 + epoch + 1)  # dropout draws: per epoch, so a resume equals a run
    model.train()
    order = torch.randperm(len(train_set), generator=tgen).numpy()
    # the last partial batch is dropped (BatchNorm wants > 1)
    loader = BatchLoader(
        train_set,
        order,
        opts.batch_size,
        rng,
        points=opts.points,
        augment=opts.augment,
        max_offset=opts.max_offset,
        model=opts.model,
        ahead=opts.prefetch,
    )
    forward = make_forward(model, opts.engine, precision)
    loss_sum, correct, seen = 0.0, 0, 0
    bar = tqdm(loader, desc=f"epoch {epoch}/{opts.epochs}", leave=False, disable=not opts.progress)
    for x, y in bar:
        optimizer.zero_grad(set_to_none=True)
        logits = forward(x)
        loss = loss_fn(logits, y)
        loss.backward()
        optimizer.step()
        loss_sum += float(loss.detach()) * len(y)
        correct += int((logits.detach().argmax(1) == y).sum())
        seen += len(y)
        bar.set_postfix(loss=f"{loss_sum / seen:.3f}", acc=f"{correct / seen:.3f}")
    return loss_sum / max(seen, 1), correct / max(seen, 1)


def make_forward(model: nn.Module, engine: str, precision: str) -> Any:
    """The training forward pass: the fast channels-last PointNet step (cell/training/fast.py)
    or the model's own forward (the reference step, and the GPD models)."""
    from cell.scoring.pointnet import PointNetGPD

    if engine == "fast" and isinstance(model, PointNetGPD):
        from cell.training.fast import fast_forward

        return lambda x: fast_forward(model, x, precision)
    if precision != "fp32":
        raise ValueError(f"the {engine} step of a {type(model).__name__} runs fp32 only, got {precision!r}")
    return model


def _test_metrics(model: nn.Module, test_set: Any, opts: TrainOptions) -> dict[str, float]:
    if not len(test_set):
        return {"accuracy": float("nan"), "best_class_precision": float("nan")}
    probs = predict(model, test_set.crops, opts.model)
    return accuracy_metrics(probs.argmax(1), test_set.labels, opts.classes)


def _checkpoint(
    path: Path,
    opts: TrainOptions,
    model: nn.Module,
    optimizer: Any,
    scheduler: Any,
    history: list[dict[str, float]],
    best: dict[str, Any],
    epoch: int,
    data_key: str,
) -> None:
    _torch_save_atomic(
        {
            "options": {k: getattr(opts, k) for k in _RESUME_KEYS},
            "schedule": {"step": opts.step, "gamma": opts.lr_gamma},
            "thresholds": load_thresholds(opts.dataset),
            "dataset": data_key,
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "history": history,
            "best": best,
            "epoch": epoch,
        },
        path,
    )


def load_thresholds(dataset: str | Path) -> dict[str, Any]:
    from cell.dataset.store import read_manifest

    return dict(read_manifest(dataset).get("thresholds", {}))
