"""Table I evaluation: accuracy (all classes) and best-class precision on the test split, for
single-view and full clouds, of one or more weights files, in the layout of the paper's Table I."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

from cell.dataset.store import read_manifest
from cell.errors import UserError
from cell.scoring.weights import load_weights
from cell.training.data import load_split, select_points
from cell.training.metrics import accuracy_metrics, predict
from robots.fileio import write_text_atomic

log = logging.getLogger(__name__)

# The paper's Table I (accuracy %, 1-view / full).
PAPER_TABLE_I: dict[str, dict[str, float]] = {
    "GPD 3ch w/o dropout": {"single": 76.36, "full": 81.38},
    "GPD 3ch w/ dropout": {"single": 76.42, "full": 82.50},
    "GPD 12ch w/o dropout": {"single": 79.34, "full": 83.50},
    "GPD 12ch w/ dropout": {"single": 79.96, "full": 84.29},
    "Ours 2-class all": {"single": 84.75, "full": 91.81},
    "Ours 2-class best": {"single": 86.26, "full": 92.18},
    "Ours 3-class all": {"single": 79.45, "full": 84.15},
    "Ours 3-class best": {"single": 90.37, "full": 89.76},
}
PAPER_PARAMS = {"GPD 3ch": "3.63M", "GPD 12ch": "3.64M", "Ours": "1.60M"}


def column_names(meta: dict[str, Any]) -> list[tuple[str, str]]:
    """(Table I column, metric key) pairs a weights file fills."""
    kind, c = meta["model"], int(meta["classes"])
    if kind in ("gpd3", "gpd12"):
        ch = "3ch" if kind == "gpd3" else "12ch"
        drop = "w/ dropout" if meta.get("dropout") else "w/o dropout"
        name = f"GPD {ch} {drop}" + ("" if c == 2 else f" ({c}-class)")
        return [(name, "accuracy")]
    base = "Ours" if kind == "pointnetgpd" else "Ours w/o T-Net"
    return [(f"{base} {c}-class all", "accuracy"), (f"{base} {c}-class best", "best_class_precision")]


def evaluate(dataset: str | Path, weights: list[str | Path], views: list[str]) -> dict[str, Any]:
    """Metrics per weights file and view kind, plus the Table I cells they fill."""
    results: dict[str, Any] = {"dataset": str(dataset), "models": [], "table": {}}
    labels = dict(read_manifest(dataset).get("thresholds", {}))
    taken: dict[str, str] = {}  # Table I column -> the weights file that fills it
    for w in weights:
        model, meta = load_weights(w)
        entry: dict[str, Any] = {"weights": str(w), "meta": meta, "views": {}}
        trained = meta.get("thresholds")
        if trained and trained != labels:  # accuracy against labels the model was not trained for
            log.warning("%s was trained on labels with thresholds %s; %s labels with %s", w, trained, dataset, labels)
            entry["thresholds_differ"] = {"trained": trained, "dataset": labels}
        for view in views:
            split = load_split(dataset, "test", view, int(meta["classes"]))
            if len(split.labels) == 0:
                raise UserError(f"{dataset} has no test rows ({view} views): nothing to evaluate on")
            crops = select_points(split.crops, int(meta["points"]), int(meta.get("seed", 0)) + 1)
            probs = predict(model, crops, meta["model"])
            m = accuracy_metrics(
                probs.argmax(1) if len(probs) else probs.reshape(0), split.labels, int(meta["classes"])
            )
            entry["views"][view] = m
            for name, key in column_names(meta):
                # two files of one kind and class count: the second had the first's column (and
                # hid it); each gets its own, the later ones named by their file
                col = (
                    name
                    if taken.setdefault(name, str(w)) == str(w)
                    else f"{name} ({Path(w).parent.name}/{Path(w).name})"
                )
                results["table"].setdefault(col, {})[view] = 100.0 * float(m[key])
                results["table"][col]["params"] = int(sum(p.numel() for p in model.parameters()))
        results["models"].append(entry)
    return results


def _fmt(v: float | None) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}%"


def table_markdown(results: dict[str, Any]) -> str:
    """Rows: #params, 1-view, full; columns: the paper's models, ours next to the paper's."""
    cols = list(PAPER_TABLE_I)
    cols += [c for c in results["table"] if c not in cols]
    lines = ["| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    ours = results["table"]
    params = [f"{ours[c]['params'] / 1e6:.2f}M" if c in ours else "—" for c in cols]
    lines.append("| #Params (ours) | " + " | ".join(params) + " |")
    for view, label in (("single", "1-view"), ("full", "full cloud")):
        lines.append(f"| {label} (ours) | " + " | ".join(_fmt(ours.get(c, {}).get(view)) for c in cols) + " |")
        lines.append(
            f"| {label} (paper) | " + " | ".join(_fmt(PAPER_TABLE_I.get(c, {}).get(view)) for c in cols) + " |"
        )
    return "\n".join(lines) + "\n"


def _no_nan(obj: Any) -> Any:
    """NaN (no crop predicted in the best class) as JSON null."""
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_no_nan(v) for v in obj]
    return obj


def write_results(results: dict[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    j, md = out / "table1.json", out / "table1.md"
    write_text_atomic(j, json.dumps(_no_nan(results), indent=1, default=str, allow_nan=False) + "\n")
    write_text_atomic(md, "# Table I (test objects unseen in training)\n\n" + table_markdown(results))
    return j, md
