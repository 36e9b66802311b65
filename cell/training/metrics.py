"""Classification metrics of Table I: accuracy over all classes and precision of the best class."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from cell.training.data import to_input


def accuracy_metrics(pred: np.ndarray, labels: np.ndarray, classes: int) -> dict[str, float | int | list]:
    """``accuracy`` (all classes), ``best_class_precision`` (of the grasps predicted in the top
    class, the share truly in it: what a robot picking the top class relies on), confusion."""
    pred = np.asarray(pred, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    top = classes - 1
    n_top = int((pred == top).sum())
    conf = np.zeros((classes, classes), dtype=np.int64)
    np.add.at(conf, (labels, pred), 1)
    return {
        "n": int(len(labels)),
        "accuracy": float((pred == labels).mean()) if len(labels) else float("nan"),
        "best_class_precision": float((labels[pred == top] == top).mean()) if n_top else float("nan"),
        "predicted_best": n_top,
        "confusion": conf.tolist(),  # rows = true class, columns = predicted
    }


def predict(model: nn.Module, crops: np.ndarray, model_kind: str, batch_size: int = 256) -> np.ndarray:
    """Class probabilities (M, C) of the model in eval mode (PointNets through the folded path), in
    batches of ``batch_size`` crops: a whole test split at once would hold every point's 1024
    features (40,000 crops x 256 points: 42 GB)."""
    was_training = model.training
    model.eval()
    outs = []
    if model_kind.startswith("pointnet") and len(crops):
        from cell.scoring.inference import FoldedPointNet

        folded = FoldedPointNet(model)  # type: ignore[arg-type]
        for i in range(0, len(crops), batch_size):
            batch = torch.from_numpy(np.ascontiguousarray(crops[i : i + batch_size]))
            outs.append(folded.probabilities(batch).numpy())
        model.train(was_training)
        return np.concatenate(outs)
    with torch.inference_mode():
        for i in range(0, len(crops), batch_size):
            outs.append(torch.softmax(model(to_input(crops[i : i + batch_size], model_kind)), dim=1).numpy())
    model.train(was_training)
    if not outs:
        return np.zeros((0, 2), dtype=np.float32)
    return np.concatenate(outs)
