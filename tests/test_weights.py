"""Weights files (cell/scoring/weights.py): what is written, what is refused on reading, and what
a loaded model is; each refusal's message names the file and the problem (issue #22's mutation
run found these untested: its heavier tests timed out under mutation)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from torch import nn

import cell.scoring.weights as W
from cell.scoring.gpd import GPDNet
from cell.scoring.pointnet import PointNetGPD
from cell.scoring.weights import FORMAT, WeightsError, build_model, load_weights, read_weights, save_weights

META = {"model": "pointnetgpd", "classes": 2, "points": 64, "thresholds": [0.5]}


def _saved(tmp_path: Path, kind: str = "pointnetgpd", classes: int = 2, **meta) -> Path:
    path = tmp_path / f"{kind}_{classes}.pt"
    net = build_model(kind, classes, bool(meta.get("dropout", False)))
    save_weights(path, net, {**META, **meta, "model": kind, "classes": classes})
    return path


def _file(state: object = None, **meta: object) -> dict:
    return {"format": FORMAT, "meta": {**META, **meta}, "state_dict": {} if state is None else state}


def _blob(path: Path, blob: object) -> Path:
    torch.save(blob, path)
    return path


@pytest.mark.parametrize(
    "kind, classes, dropout, net, tnet, channels",
    [
        ("pointnetgpd", 2, False, PointNetGPD, True, None),
        ("pointnet-notnet", 3, False, PointNetGPD, False, None),
        ("gpd3", 2, True, GPDNet, None, 3),
        ("gpd12", 3, False, GPDNet, None, 12),
    ],
)
def test_build_model(kind, classes, dropout, net, tnet, channels) -> None:
    m = build_model(kind, classes, dropout)
    assert type(m) is net and m.classes == classes
    if tnet is not None:
        assert m.use_tnet is tnet and (m.tnet is not None) is tnet
    else:
        assert m.channels == channels
        assert any(isinstance(x, nn.Dropout) for x in m.modules()) is dropout
    with pytest.raises(ValueError, match=r"unknown model kind 'gpd4' \(expected one of pointnetgpd, pointnet-notnet"):
        build_model("gpd4", 2)


def test_round_trip_and_atomic_write(tmp_path: Path) -> None:
    path = _saved(tmp_path, "gpd3", 2, dropout=True, note="x")
    meta, state = read_weights(path)
    assert meta == {**META, "model": "gpd3", "classes": 2, "dropout": True, "note": "x"}
    assert set(state) == set(build_model("gpd3", 2, True).state_dict())
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left
    net, meta2 = load_weights(path, classes=2, points=64, model="gpd3")
    assert not net.training and meta2 == meta
    for key, value in net.state_dict().items():
        assert torch.equal(value, state[key])
    with pytest.raises(ValueError, match="weights metadata needs 'points'"):
        save_weights(tmp_path / "b.pt", build_model("gpd3", 2), {"model": "gpd3", "classes": 2})


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    before = path.read_bytes()
    with pytest.raises(Exception):  # noqa: B017 - a lambda cannot be pickled: torch.save fails half-way
        save_weights(path, build_model("pointnetgpd", 2), {**META, "hook": lambda: None})
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [path.name]


@pytest.mark.parametrize(
    "blob, message",
    [
        ([1, 2], "is not a cell weights file (expected format 'cell.scoring.weights/1')"),
        ({"format": "other/1", "meta": {}, "state_dict": {}}, "is not a cell weights file"),
        ({"format": FORMAT, "state_dict": {}}, "lacks 'meta' or 'state_dict'"),
        ({"format": FORMAT, "meta": META, "state_dict": [1]}, "lacks 'meta' or 'state_dict'"),
        (_file(model="resnet"), "unknown model kind 'resnet'"),
        (_file(classes=4), "metadata classes = 4 is not an integer in [2, 3]"),
        (_file(classes=1), "metadata classes = 1 is not"),
        (_file(classes=True), "metadata classes = True is not"),
        (_file(classes="2"), "metadata classes = '2' is not"),
        (_file(points=0), "metadata points = 0 is not an integer in [1, 100000]"),
        (_file(points=100_001), "metadata points = 100001 is not"),
        (_file(points=None), "points = None"),
        (_file({"w": [1.0]}), "state_dict entry 'w' is not a tensor"),
        (_file({"w": torch.tensor([1.0, float("nan")])}), "w holds NaN or inf"),
        (_file({"b": torch.tensor([float("-inf")])}), "b holds NaN or inf"),
    ],
)
def test_bad_files_are_refused_by_name(tmp_path: Path, blob: object, message: str) -> None:
    path = _blob(tmp_path / "bad.pt", blob)
    with pytest.raises(WeightsError, match=f"^weights file {re.escape(str(path))}:? .*{re.escape(message)}"):
        read_weights(path)


def test_edges_of_the_metadata_ranges_are_accepted(tmp_path: Path) -> None:
    for meta in ({"classes": 3}, {"points": 1}, {"points": 100_000}):
        read_weights(_blob(tmp_path / "ok.pt", _file(**meta)))
    ints = _file({"n": torch.tensor([3, 4])})  # not floating point: no NaN check
    assert torch.equal(read_weights(_blob(tmp_path / "ints.pt", ints))[1]["n"], torch.tensor([3, 4]))


def test_missing_and_corrupt_files(tmp_path: Path) -> None:
    with pytest.raises(WeightsError, match=f"^weights file {re.escape(str(tmp_path / 'none.pt'))} does not exist$"):
        read_weights(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(WeightsError, match=r"is corrupt or not a torch weights file \(\w+\)$"):
        read_weights(junk)


def test_load_checks_what_the_caller_expects(tmp_path: Path) -> None:
    path = _saved(tmp_path, "pointnetgpd", 3)
    with pytest.raises(WeightsError, match=r"is a 3-class model, 2 classes were asked for$"):
        load_weights(path, classes=2)
    with pytest.raises(WeightsError, match=r"holds a pointnetgpd model, not gpd12$"):
        load_weights(path, model="gpd12")
    with pytest.raises(WeightsError, match=r"expects 64 points per crop, got 128$"):
        load_weights(path, points=128)
    net, _ = load_weights(path, classes=3, points=64, model="pointnetgpd")
    assert net.classes == 3 and net.use_tnet


def test_weights_of_another_shape_are_refused(tmp_path: Path) -> None:
    path = _saved(tmp_path, "pointnet-notnet", 2)
    _, state = read_weights(path)
    meta = {**META, "model": "pointnetgpd"}  # says T-Net, holds none
    liar = _blob(tmp_path / "liar.pt", _file(state, **meta))
    with pytest.raises(WeightsError, match=r"does not fit a 2-class pointnetgpd model: .*Missing key\(s\)"):
        load_weights(liar)


def test_shipped_weights(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for classes in (2, 3):
        assert W.shipped_weights(classes) == W.SHIPPED_DIR / f"pointnetgpd_{classes}class.pt"
        assert W.shipped_weights(classes).is_file()
    monkeypatch.setattr(W, "SHIPPED_DIR", tmp_path)
    with pytest.raises(WeightsError) as err:
        W.shipped_weights(2, "gpd3")
    assert str(err.value) == (
        f"no shipped 2-class gpd3 weights in this package ({tmp_path / 'gpd3_2class.pt'} is missing); "
        "train one with `cell train` and pass it with scoring.weights=FILE"
    )


class _Bomb:
    """Unpickling this runs code (writes a marker file): what a malicious weights file would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (Path.write_text, (self.marker, "pwned"))


def test_malicious_weights_are_refused_without_running(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    f = tmp_path / "evil.pt"
    state = {k: v for k, v in PointNetGPD(2).state_dict().items()}
    torch.save({"format": "cell.scoring.weights/1", "meta": {"model": "pointnetgpd", "classes": 2, "points": 256,
                "x": _Bomb(marker)}, "state_dict": state}, f)  # fmt: skip
    with pytest.raises(WeightsError, match="corrupt or not a torch weights file"):
        load_weights(f)
    assert not marker.exists()


def test_the_environment_cannot_switch_the_safe_loader_off(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """torch honours TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD where weights_only is left to its default:
    the loader must ask for weights_only=True itself."""
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    test_malicious_weights_are_refused_without_running(tmp_path)


def test_a_file_saved_on_a_gpu_loads_on_a_cpu(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Weights trained on a GPU record their tensors' device; this CPU must map them to itself."""
    import torch.serialization as serialization

    net = build_model("gpd3", 2)
    with monkeypatch.context() as m:
        m.setattr(serialization, "location_tag", lambda storage: "cuda:0")  # as a CUDA tensor is tagged
        path = _blob(tmp_path / "gpu.pt", _file(net.state_dict(), model="gpd3", classes=2))
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA"):
            torch.load(path, weights_only=True)  # what an unmapped load does here
    loaded, _ = load_weights(path)
    for key, value in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value)


def test_a_failed_write_reports_its_own_error_even_when_the_temporary_is_gone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def save_then_fail(obj: object, where: str) -> None:
        Path(where).unlink()  # e.g. a disk cleaner took it
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", save_then_fail)
    with pytest.raises(OSError, match="^disk full$"):
        save_weights(tmp_path / "w.pt", build_model("gpd3", 2), {**META, "model": "gpd3", "classes": 2})
    assert list(tmp_path.iterdir()) == []


def test_a_file_is_written_into_missing_folders(tmp_path: Path) -> None:
    path = _saved(tmp_path / "a" / "b")
    assert path.parent == tmp_path / "a" / "b" and read_weights(path)[0]["model"] == "pointnetgpd"


def test_the_temporary_file_is_a_hidden_sibling_of_the_target(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Beside the target (os.replace is atomic only within one file system), named after it."""
    written: list[Path] = []
    save = torch.save

    def spy(obj: object, where: str) -> None:
        written.append(Path(where))
        save(obj, where)

    monkeypatch.setattr(torch, "save", spy)
    target = tmp_path / "w.pt"
    save_weights(target, build_model("gpd3", 2), {**META, "model": "gpd3", "classes": 2})
    (tmp,) = written
    assert tmp.parent == tmp_path and tmp.name.startswith(".w.pt.") and not tmp.exists() and target.is_file()


def test_a_corrupt_file_names_the_kind_of_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"PK\x03\x04 a torn zip")
    with pytest.raises(WeightsError) as info:
        read_weights(junk)
    kind = re.search(r"\((\w+)\)$", str(info.value))
    assert kind is not None and kind.group(1) not in ("NoneType", "Exception"), str(info.value)


def test_a_file_without_a_dropout_flag_has_no_dropout(tmp_path: Path) -> None:
    net = build_model("gpd12", 2, False)
    path = _blob(tmp_path / "old.pt", _file(net.state_dict(), model="gpd12", classes=2))  # no "dropout" key
    loaded, meta = load_weights(path)
    assert "dropout" not in meta and not any(isinstance(m, nn.Dropout) for m in loaded.modules())


def test_a_misfit_quotes_the_first_three_lines_of_torchs_report(tmp_path: Path) -> None:
    state = build_model("gpd12", 3).state_dict()  # 12 channels and a 3-class head, saved as a 2-class gpd3
    path = _blob(tmp_path / "misfit.pt", _file(state, model="gpd3", classes=2))
    with pytest.raises(RuntimeError) as torch_says:
        build_model("gpd3", 2).load_state_dict(state)
    lines = [line.strip() for line in str(torch_says.value).strip().splitlines()]
    assert len(lines) > 3  # else the cut would not show
    with pytest.raises(WeightsError) as info:
        load_weights(path)
    assert str(info.value).endswith("model: " + " ".join(lines[:3]))


def test_a_file_damaged_in_a_copy_is_refused_not_scored_with(tmp_path: Path) -> None:
    """64 bytes flipped in the middle of the largest tensor: torch.load never checks the zip's CRCs,
    so the damaged model loaded (a review's: 40 points worse in `cell evaluate`, a normal-looking run)."""
    import zipfile

    good = W.shipped_weights(2)
    with zipfile.ZipFile(good) as z:
        big = max(z.infolist(), key=lambda i: i.file_size)
    data = bytearray(good.read_bytes())
    start = big.header_offset + 30 + len(big.filename.encode()) + len(big.extra) + big.file_size // 2
    data[start : start + 64] = bytes(b ^ 0xFF for b in data[start : start + 64])
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match=r"flipped.pt is corrupt: its member .* fails its CRC check"):
        read_weights(bad)
    read_weights(good)


def test_a_batch_norm_variance_that_is_not_positive_is_refused(tmp_path: Path) -> None:
    """Finite, so the NaN check passed: every probability then came out NaN."""
    model, meta = load_weights(W.shipped_weights(2))
    name, var = next((k, v) for k, v in model.state_dict().items() if k.endswith("running_var"))
    var.fill_(-1.0)
    path = tmp_path / "negvar.pt"
    save_weights(path, model, meta)
    with pytest.raises(WeightsError, match=f"{name} holds a variance <= 0"):
        read_weights(path)
