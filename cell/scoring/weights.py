"""Weights files: a state dict plus metadata, loaded with ``torch.load(weights_only=True)``.

A file holds ``{"format": FORMAT, "meta": {...}, "state_dict": {...}}``. ``meta`` says what the
weights are for: ``model`` (pointnetgpd | pointnet-notnet | gpd3 | gpd12), ``classes``,
``points`` (crop size trained on), ``thresholds``, ``dropout``, and free-form training info.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from cell.errors import UserError

FORMAT = "cell.scoring.weights/1"
MODEL_KINDS = ("pointnetgpd", "pointnet-notnet", "gpd3", "gpd12")
SHIPPED_DIR = Path(__file__).resolve().parent / "weights"


class WeightsError(UserError):
    """A weights file is missing, corrupt, or not for the requested model."""


def build_model(kind: str, classes: int, dropout: bool = False) -> nn.Module:
    from cell.scoring.gpd import GPDNet
    from cell.scoring.pointnet import PointNetGPD

    if kind in ("pointnetgpd", "pointnet-notnet"):
        return PointNetGPD(classes, use_tnet=kind == "pointnetgpd")
    if kind in ("gpd3", "gpd12"):
        return GPDNet(int(kind[3:]), classes, dropout=dropout)
    raise ValueError(f"unknown model kind {kind!r} (expected one of {', '.join(MODEL_KINDS)})")


def save_weights(path: str | Path, model: nn.Module, meta: dict[str, Any]) -> None:
    """Write atomically (temporary file in the same folder, then rename)."""
    for key in ("model", "classes", "points"):
        if key not in meta:
            raise ValueError(f"weights metadata needs {key!r}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    os.close(fd)
    try:
        torch.save({"format": FORMAT, "meta": dict(meta), "state_dict": state}, tmp)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):  # never hide the error that got us here
            os.unlink(tmp)
        raise


def read_weights(path: str | Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """(meta, state_dict) of a weights file; WeightsError naming the file on any problem."""
    p = Path(path)
    if not p.is_file():
        raise WeightsError(f"weights file {p} does not exist")
    _check_archive(p)
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle/zip errors vary by corruption kind
        # torch's own message suggests weights_only=False, which we never do: keep only the kind.
        raise WeightsError(f"weights file {p} is corrupt or not a torch weights file ({type(exc).__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise WeightsError(f"weights file {p} is not a cell weights file (expected format {FORMAT!r})")
    meta, state = blob.get("meta"), blob.get("state_dict")
    if not isinstance(meta, dict) or not isinstance(state, dict):
        raise WeightsError(f"weights file {p} lacks 'meta' or 'state_dict'")
    if meta.get("model") not in MODEL_KINDS:
        raise WeightsError(f"weights file {p}: unknown model kind {meta.get('model')!r}")
    _check_meta(p, meta)
    for name, t in state.items():
        if not isinstance(t, torch.Tensor):
            raise WeightsError(f"weights file {p}: state_dict entry {name!r} is not a tensor")
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise WeightsError(f"weights file {p}: {name} holds NaN or inf values")
        if name.endswith("running_var") and not bool((t > 0).all()):  # a variance <= 0 makes every score NaN
            raise WeightsError(f"weights file {p}: {name} holds a variance <= 0")
    return meta, state


def _check_archive(p: Path) -> None:
    """A torch file is a zip whose members carry CRC-32s that torch.load never checks: a file damaged
    in a copy loaded, and scored 40 points worse without a word."""
    try:
        with zipfile.ZipFile(p) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError):
        return  # not a zip (a legacy torch file, or not torch at all): torch.load decides
    if bad is not None:
        raise WeightsError(f"weights file {p} is corrupt: its member {bad} fails its CRC check")


def _check_meta(p: Path, meta: dict[str, Any]) -> None:
    """The fields a scorer relies on, with their types and ranges."""
    for key, lo, hi in (("classes", 2, 3), ("points", 1, 100_000)):
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise WeightsError(f"weights file {p}: metadata {key} = {v!r} is not an integer in [{lo}, {hi}]")


def load_weights(
    path: str | Path, *, classes: int | None = None, points: int | None = None, model: str | None = None
) -> tuple[nn.Module, dict[str, Any]]:
    """The model (eval mode) and its metadata; checks the file against what the caller expects."""
    p = Path(path)
    meta, state = read_weights(p)
    if classes is not None and int(meta["classes"]) != classes:
        raise WeightsError(f"weights file {p} is a {meta['classes']}-class model, {classes} classes were asked for")
    if model is not None and meta["model"] != model:
        raise WeightsError(f"weights file {p} holds a {meta['model']} model, not {model}")
    if points is not None and points != int(meta["points"]):
        raise WeightsError(f"weights file {p} expects {meta['points']} points per crop, got {points}")
    net = build_model(meta["model"], int(meta["classes"]), meta.get("dropout") is True)
    try:
        net.load_state_dict(state)  # strict (torch's default): every key, every shape
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise WeightsError(
            f"weights file {p} does not fit a {meta['classes']}-class {meta['model']} model: "
            + " ".join(line.strip() for line in first[:3])
        ) from None
    net.eval()
    return net, meta


def shipped_weights(classes: int, model: str = "pointnetgpd") -> Path:
    """The weights file shipped in the package for this model, or WeightsError saying none is."""
    p = SHIPPED_DIR / f"{model}_{classes}class.pt"
    if not p.is_file():
        raise WeightsError(
            f"no shipped {classes}-class {model} weights in this package ({p} is missing); "
            "train one with `cell train` and pass it with scoring.weights=FILE"
        )
    return p
