"""Training and Table-I evaluation on a small generated dataset (docs/dataset-format.md)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cell.grasping.hand import ROBOTIQ_2F85
from cell.scoring.weights import load_weights
from cell.training.data import load_split, random_offsets, select_points
from cell.training.evaluate import evaluate, table_markdown, write_results
from cell.training.metrics import accuracy_metrics, predict
from cell.training.synthetic import write_synthetic_dataset
from cell.training.train import TrainOptions, train


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_dataset(tmp_path_factory.mktemp("ds"), grasps_per_object=50, objects=6, points=128)


def _opts(dataset: Path, out: Path, **kw: object) -> TrainOptions:
    base = dict(
        dataset=str(dataset),
        out=str(out),
        classes=2,
        points=64,
        epochs=4,
        batch_size=16,
        lr=0.001,
        lr_step=2,
        progress=False,
        threads=1,
    )
    base.update(kw)
    return TrainOptions(**base)  # type: ignore[arg-type]


def test_augmentation_keeps_points_in_closing_area() -> None:
    rng = np.random.default_rng(0)
    crops = rng.uniform([0.0, -0.02, -0.005], [0.03, 0.02, 0.005], size=(50, 100, 3)).astype(np.float32)
    out = random_offsets(crops, rng)
    h = ROBOTIQ_2F85
    assert out.min(axis=(0, 1))[0] >= -1e-7 and out.max(axis=(0, 1))[0] <= h.finger_length + 1e-7
    assert np.abs(out[..., 1]).max() <= 0.5 * h.max_width + 1e-7
    assert np.abs(out[..., 2]).max() <= 0.5 * h.finger_width + 1e-7
    shift = (out - crops)[:, 0, :]
    assert np.abs(shift).max() > 1e-3  # it does move the crops
    np.testing.assert_allclose(out - crops, np.broadcast_to(shift[:, None], out.shape), atol=1e-6)  # rigid


def test_metrics_best_class_precision() -> None:
    m = accuracy_metrics(np.array([2, 2, 1, 0, 2]), np.array([2, 1, 1, 0, 0]), 3)
    assert m["accuracy"] == pytest.approx(3 / 5)
    assert m["best_class_precision"] == pytest.approx(1 / 3)
    assert m["confusion"][0] == [1, 0, 1]


def test_predict_in_batches_gives_the_whole_batchs_probabilities() -> None:
    # a whole test split through the folded path at once held every point's features (tens of
    # GB): predict goes in batches, and a batch that does not divide the crops changes nothing
    from cell.scoring.inference import FoldedPointNet
    from cell.scoring.pointnet import PointNetGPD, gaussian_init

    net = PointNetGPD(3)
    gaussian_init(net, 0)
    net.eval()
    crops = np.random.default_rng(0).uniform(-0.04, 0.04, (23, 64, 3)).astype(np.float32)
    whole = FoldedPointNet(net).probabilities(torch.from_numpy(crops)).numpy()
    for bs in (1, 5, 23, 256):
        np.testing.assert_allclose(predict(net, crops, "pointnetgpd", batch_size=bs), whole, atol=1e-5)
    assert predict(net, crops[:0], "pointnetgpd").shape[0] == 0


@pytest.mark.slow
def test_tiny_training_lowers_loss_beats_chance_and_resumes(dataset: Path, tmp_path: Path) -> None:
    s = train(_opts(dataset, tmp_path / "a"))
    out = tmp_path / "a"
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]
    lrs = [float(r["lr"]) for r in rows]
    assert lrs[0] == lrs[1] > lrs[2] == lrs[3]  # the schedule decays (built once)
    assert (out / "accuracy.png").read_bytes()[:4] == b"\x89PNG"

    # loss on the training crops before (fresh init) and after training
    model, meta = load_weights(out / "best.pt", classes=2, points=64)
    test = load_split(dataset, "test", "all", 2)
    crops = select_points(test.crops, 64, 1)
    chance = max(np.mean(test.labels), 1 - np.mean(test.labels))
    acc = float((predict(model, crops, "pointnetgpd").argmax(1) == test.labels).mean())
    assert acc > chance + 0.05, (acc, chance)
    assert s["best"]["test_acc"] == pytest.approx(acc)
    assert float(rows[-1]["train_loss"]) < float(rows[0]["train_loss"])
    from cell.scoring.pointnet import PointNetGPD, gaussian_init

    init = PointNetGPD(2)
    gaussian_init(init, 0)
    train_split = load_split(dataset, "train", "all", 2)
    x = torch.from_numpy(select_points(train_split.crops, 64, 0))
    y = torch.from_numpy(train_split.labels)
    ce = torch.nn.CrossEntropyLoss()
    with torch.inference_mode():
        assert float(ce(model(x), y)) < float(ce(init.eval()(x), y))


@pytest.mark.slow
def test_resumed_training_equals_uninterrupted(dataset: Path, tmp_path: Path) -> None:
    quick = dict(epochs=2, lr_step=1, max_train=64)
    train(_opts(dataset, tmp_path / "a", **quick))
    train(_opts(dataset, tmp_path / "b", **{**quick, "epochs": 1}))
    train(_opts(dataset, tmp_path / "b", **quick))  # continues from b's checkpoint
    a = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 2
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], b["model"][k])
    rows_a = list(csv.DictReader((tmp_path / "a" / "history.csv").open()))
    rows_b = list(csv.DictReader((tmp_path / "b" / "history.csv").open()))
    assert [r["train_loss"] for r in rows_b] == [r["train_loss"] for r in rows_a]

    # a resume with other options is refused, naming the checkpoint
    from cell.errors import UserError

    with pytest.raises(UserError, match="checkpoint .* other options .*classes"):
        train(_opts(dataset, tmp_path / "b", classes=3, **quick))
    with pytest.raises(UserError, match="other options .*max_train"):  # another subset of the data
        train(_opts(dataset, tmp_path / "b", **{**quick, "max_train": 80}))


@pytest.mark.slow
def test_gpd_training_and_table_i(dataset: Path, tmp_path: Path) -> None:
    train(_opts(dataset, tmp_path / "g", model="gpd3", epochs=1, dropout=True, max_train=96))
    train(_opts(dataset, tmp_path / "p3", classes=3, epochs=1, model="pointnet-notnet"))
    res = evaluate(dataset, [tmp_path / "g" / "best.pt", tmp_path / "p3" / "best.pt"], ["single", "full"])
    table = res["table"]
    assert set(table) == {"GPD 3ch w/ dropout", "Ours w/o T-Net 3-class all", "Ours w/o T-Net 3-class best"}
    for name, col in table.items():
        for view in ("single", "full"):  # best-class precision is NaN when no crop is predicted best
            assert 0.0 <= col[view] <= 100.0 or (name.endswith("best") and np.isnan(col[view]))
    assert table["GPD 3ch w/ dropout"]["params"] == 3_628_072
    md = table_markdown(res)
    assert "1-view (paper)" in md and "84.75%" in md
    j, m = write_results(res, tmp_path / "eval")
    saved = json.loads(j.read_text())["table"]
    assert saved["GPD 3ch w/ dropout"]["single"] == pytest.approx(table["GPD 3ch w/ dropout"]["single"])
    assert m.read_text().startswith("# Table I")


def test_cli_train_rejects_bad_options(dataset: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cell.cli import app

    r = CliRunner().invoke(app, ["train", "--dataset", str(dataset), "--out", str(tmp_path), "--classes", "4"])
    assert isinstance(r.exception, Exception) and "--classes must be 2 or 3" in str(r.exception)
    r = CliRunner().invoke(app, ["evaluate", "--dataset", str(dataset), "--weights", str(tmp_path / "x.pt")])
    assert "x.pt does not exist" in str(r.exception)
    # without --out a table already next to the weights is kept (before: the shipped table1 was rewritten)
    (tmp_path / "x.pt").write_bytes(b"")
    (tmp_path / "table1.md").write_text("# Table I (shipped)\n")
    r = CliRunner().invoke(app, ["evaluate", "--dataset", str(dataset), "--weights", str(tmp_path / "x.pt")])
    assert "holds table1.md already: give --out" in str(r.exception)
    assert (tmp_path / "table1.md").read_text() == "# Table I (shipped)\n"


def test_bad_training_options_are_refused_before_anything_is_written(dataset: Path, tmp_path: Path) -> None:
    """Before: --lr inf trained 1.6M NaN weights and saved them as best.pt with exit 0; --max-train 0
    trained on nothing; --threads 0, --lr nan, --seed -1 were tracebacks from torch or numpy."""
    from cell.errors import UserError

    bad = [
        ({"lr": float("inf")}, "--lr must be a finite number >= 0"),
        ({"lr": float("nan")}, "--lr must be"),
        ({"lr": -1.0}, "--lr must be"),
        ({"lr_step": -3}, "--lr-step must be >= 0"),
        ({"max_train": 0}, "--max-train must be at least 1"),
        ({"max_test": -1}, "--max-test must be at least 1"),
        ({"threads": 0}, "--threads must be at least 1"),
        ({"seed": -1}, "--seed must be >= 0"),
    ]
    for kw, says in bad:
        with pytest.raises(UserError, match=says):
            train(_opts(dataset, tmp_path / "bad", **kw))
    with pytest.raises(UserError, match="does not exist|not a dataset|manifest"):
        train(_opts(tmp_path / "nowhere", tmp_path / "bad2"))
    assert not (tmp_path / "bad").exists() and not (tmp_path / "bad2").exists()  # no half-made folder


def test_a_huge_learning_rate_that_diverges_saves_no_nan_model(dataset: Path, tmp_path: Path) -> None:
    from cell.errors import UserError

    with pytest.raises(UserError, match="diverged in epoch 1"):
        train(_opts(dataset, tmp_path / "d", lr=1e30, epochs=1))
    assert not (tmp_path / "d" / "best.pt").exists()


def test_a_resume_on_another_dataset_is_refused(dataset: Path, tmp_path: Path) -> None:
    """Before: the checkpoint of one dataset continued on another, and the summary named the second.
    The other one here has the same objects, splits and row counts: only its content differs."""
    from cell.errors import UserError

    other = write_synthetic_dataset(tmp_path / "ds2", grasps_per_object=50, objects=6, points=128, seed=5)
    train(_opts(dataset, tmp_path / "r", epochs=1))
    with pytest.raises(UserError, match="trained on another dataset"):
        train(_opts(other, tmp_path / "r", epochs=2))
    import shutil

    moved = shutil.copytree(dataset, tmp_path / "moved")  # the same files elsewhere are the same dataset
    assert train(_opts(moved, tmp_path / "r", epochs=2))["epochs_done"] == 2


def test_init_starts_from_a_weights_file_and_names_a_mismatch(dataset: Path, tmp_path: Path) -> None:
    """--init: the run's first epoch starts from the file's parameters (with lr 0 they stay
    exactly those), not from the seeded Gaussian init; a file of another class count or model is
    refused naming the file."""
    from cell.scoring.weights import load_weights

    first = train(_opts(dataset, tmp_path / "a", epochs=1))
    src = first["weights"]
    tuned = train(_opts(dataset, tmp_path / "b", epochs=1, lr=0.0, init=src))
    fresh = train(_opts(dataset, tmp_path / "c", epochs=1, lr=0.0))
    a, meta = load_weights(tuned["weights"])
    b, _ = load_weights(src)
    c, _ = load_weights(fresh["weights"])
    pa, pb, pc = (dict(m.named_parameters()) for m in (a, b, c))
    assert all(torch.equal(pa[k], pb[k]) for k in pb)
    assert not all(torch.equal(pc[k], pb[k]) for k in pb)
    assert meta["init"] == src
    import re

    from cell.errors import UserError

    with pytest.raises(UserError, match=f"--init {re.escape(src)}: .*2-class model, 3 classes"):
        train(_opts(dataset, tmp_path / "d", epochs=1, classes=3, init=src))
    with pytest.raises(UserError, match="--init .*missing.pt.*does not exist"):
        train(_opts(dataset, tmp_path / "e", epochs=1, init=str(tmp_path / "missing.pt")))


def test_a_resume_with_another_schedule_or_relabelled_data_is_refused(dataset: Path, tmp_path: Path) -> None:
    """--lr-step on a resume was ignored (the scheduler's saved state kept the old step, the summary
    recorded the new one), and a dataset relabelled with other thresholds (the same shards) continued."""
    import json
    import shutil

    from cell.errors import UserError

    train(_opts(dataset, tmp_path / "r", epochs=1, max_train=64))
    with pytest.raises(UserError, match="every 2 epochs .* these options say every 3"):
        train(_opts(dataset, tmp_path / "r", epochs=2, lr_step=3, max_train=64))
    other = shutil.copytree(dataset, tmp_path / "relabelled")
    man = json.loads((other / "manifest.json").read_text())
    man["thresholds"] = {**man.get("thresholds", {}), "two_class": 2.4}
    (other / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(UserError, match="trained on labels with thresholds"):
        train(_opts(other, tmp_path / "r", epochs=2, max_train=64))
    assert train(_opts(dataset, tmp_path / "r", epochs=2, max_train=64))["epochs_done"] == 2


def test_a_folder_with_a_trained_model_and_no_checkpoint_is_not_overwritten(dataset: Path, tmp_path: Path) -> None:
    """Its best.pt and history (hours of CPU) were replaced by a fresh run's without a word."""
    from cell.errors import UserError

    out = tmp_path / "t"
    train(_opts(dataset, out, epochs=1, max_train=64))
    (out / "checkpoint.pt").unlink()  # only the model was kept
    before = (out / "best.pt").read_bytes()
    with pytest.raises(UserError, match="holds best.pt and history.csv of another run .* --restart"):
        train(_opts(dataset, out, epochs=1, max_train=64))
    assert (out / "best.pt").read_bytes() == before
    train(_opts(dataset, out, epochs=1, max_train=64), resume=False)  # --restart replaces them


def test_an_evaluation_against_other_labels_says_so(dataset: Path, tmp_path: Path) -> None:
    import json
    import shutil

    from cell.training.evaluate import evaluate

    train(_opts(dataset, tmp_path / "t", epochs=1, max_train=64))
    assert "thresholds_differ" not in evaluate(dataset, [tmp_path / "t" / "best.pt"], ["single"])["models"][0]
    other = shutil.copytree(dataset, tmp_path / "relabelled")
    man = json.loads((other / "manifest.json").read_text())
    man["thresholds"] = {**man.get("thresholds", {}), "two_class": 2.4}
    (other / "manifest.json").write_text(json.dumps(man))
    got = evaluate(other, [tmp_path / "t" / "best.pt"], ["single"])["models"][0]["thresholds_differ"]
    assert got["dataset"]["two_class"] == 2.4 and got["trained"] != got["dataset"]


def test_a_dataset_without_test_rows_is_said_so(dataset: Path, tmp_path: Path) -> None:
    """One skipped object can leave a small lab's test split empty: training printed nan%, wrote a
    summary.json with bare NaN tokens, and cell evaluate wrote a table of dashes with exit 0."""
    import json
    import shutil

    from cell.errors import UserError
    from cell.training.evaluate import evaluate

    empty = shutil.copytree(dataset, tmp_path / "no_test")
    man = json.loads((empty / "manifest.json").read_text())
    man["shards"] = [s for s in man["shards"] if s["split"] != "test"]
    (empty / "manifest.json").write_text(json.dumps(man))
    train(_opts(empty, tmp_path / "t", epochs=1, max_train=64))
    summary = json.loads((tmp_path / "t" / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert summary["test_rows"] == 0 and summary["best"]["test_acc"] is None
    with pytest.raises(UserError, match="has no test rows"):
        evaluate(empty, [tmp_path / "t" / "best.pt"], ["single"])


def test_two_models_of_one_kind_get_a_column_each(dataset: Path, tmp_path: Path) -> None:
    """The second file's numbers took the first's column: the shipped model vanished from Table I."""
    from cell.training.evaluate import evaluate, table_markdown

    for run in ("a", "b"):
        train(_opts(dataset, tmp_path / run, epochs=1, max_train=64, seed=1 if run == "a" else 2))
    res = evaluate(dataset, [tmp_path / "a" / "best.pt", tmp_path / "b" / "best.pt"], ["single"])
    cols = [c for c in res["table"] if c.startswith("Ours 2-class all")]
    assert cols == ["Ours 2-class all", "Ours 2-class all (b/best.pt)"], cols
    want = [100.0 * m["views"]["single"]["accuracy"] for m in res["models"]]
    assert [res["table"][c]["single"] for c in cols] == want
    assert "Ours 2-class all (b/best.pt)" in table_markdown(res)
