"""The fast training step (cell/training/fast.py): the same numbers as the conv1d module on the
same weights (fp32), it trains (fp32 and bf16), bf16 only where the CPU has it, its kernels and
its batch loader; an interrupted run resumed equals an uninterrupted one. No timing here
(`cell bench train`)."""

from __future__ import annotations

import copy
import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from cell.scoring.inference import CpuSupport, cpu_support
from cell.scoring.pointnet import PointNetGPD, gaussian_init
from cell.training.fast import fast_forward, resolve_precision
from cell.training.loader import BatchLoader
from cell.training.pool_kernel import argmax_points, pooled_grads
from cell.training.synthetic import write_synthetic_dataset
from cell.training.train import TrainOptions, train

HAS_BF16 = cpu_support().bf16


def _model(seed: int = 0, tnet: bool = True) -> PointNetGPD:
    """A model whose BatchNorm scales have both signs (the pool takes the min where negative)."""
    torch.manual_seed(seed)
    m = PointNetGPD(2, use_tnet=tnet)
    gaussian_init(m, seed)
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm1d):
                mod.weight.normal_()
                mod.bias.normal_(0.0, 0.1)
                mod.running_mean.normal_(0.0, 0.1)
                mod.running_var.uniform_(0.5, 2.0)
        if m.tnet is not None:  # a T-Net off the identity, so that gradients reach its layers
            m.tnet.head[-1].weight.normal_(0.0, 0.01)
    return m


def _biases_before_batchnorm(model: torch.nn.Module) -> set[str]:
    out = set()
    for prefix, seq in model.named_modules():
        if isinstance(seq, torch.nn.Sequential):
            mods = list(seq)
            for i in range(len(mods) - 1):
                if isinstance(mods[i + 1], torch.nn.BatchNorm1d):
                    out.add(f"{prefix}.{i}.bias")
    return out


def _crops(b: int = 16, n: int = 128, seed: int = 0, repeats: bool = True) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, n, 3, generator=g) * 0.02
    if repeats:  # stored crops repeat points (ties in the max pool)
        x[:, n // 2 :] = x[:, : n - n // 2]
    return x


@pytest.mark.parametrize("tnet", [True, False])
def test_fp32_step_equals_the_module_forward_and_backward(tnet: bool) -> None:
    ref = _model(1, tnet).train()
    new = copy.deepcopy(ref)
    x, y = _crops(), torch.randint(0, 2, (16,), generator=torch.Generator().manual_seed(2))
    ce = torch.nn.CrossEntropyLoss()
    out_ref, out_new = ref(x), fast_forward(new, x, "fp32")
    torch.testing.assert_close(out_new, out_ref, rtol=1e-4, atol=1e-5)
    ce(out_ref, y).backward()
    ce(out_new, y).backward()
    grads_ref = dict(ref.named_parameters())
    before_bn = _biases_before_batchnorm(ref)
    for name, p in new.named_parameters():
        g_ref = grads_ref[name].grad
        assert p.grad is not None and g_ref is not None, name
        if name in before_bn:  # zero in training mode (BatchNorm subtracts the mean): both are rounding noise
            w_grad = float(grads_ref[name.replace("bias", "weight")].grad.abs().max())  # type: ignore[union-attr]
            assert float(p.grad.abs().max()) < 1e-4 * w_grad and float(g_ref.abs().max()) < 1e-4 * w_grad, name
            continue
        rel = float((p.grad - g_ref).norm() / g_ref.norm())  # of the whole tensor: entries near 0 are rounding
        assert rel < 1e-3, (name, rel)
    for (name, a), (_, b) in zip(ref.state_dict().items(), new.state_dict().items(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6, msg=name)  # running statistics, counters
    # eval mode: the running statistics, the shipped scoring semantics
    ref.eval()
    new.eval()
    with torch.no_grad():
        torch.testing.assert_close(fast_forward(new, x, "fp32"), ref(x), rtol=1e-4, atol=1e-5)


def test_shipped_weights_score_the_same_through_the_fast_forward() -> None:
    from cell.scoring.weights import load_weights, shipped_weights

    net, _ = load_weights(shipped_weights(2))
    x = _crops(8, 256, seed=3)
    with torch.no_grad():
        torch.testing.assert_close(fast_forward(net, x, "fp32"), net(x), rtol=1e-4, atol=1e-4)  # type: ignore[arg-type]


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_fast_step_lowers_the_loss(precision: str) -> None:
    if precision == "bf16" and not HAS_BF16:
        pytest.skip("no bf16 units on this CPU (emulated bf16 is too slow to train)")
    from cell.training.synthetic import synthetic_crop, synthetic_quality

    rng = np.random.default_rng(0)
    theta = np.arctan(rng.uniform(0.0, 2.2, 64))
    x = torch.from_numpy(np.stack([synthetic_crop(rng, float(t), 64) for t in theta]))
    y = torch.from_numpy((synthetic_quality(theta)[1] >= 0.6).astype(np.int64))
    model = PointNetGPD(2)
    gaussian_init(model, 0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    ce = torch.nn.CrossEntropyLoss()
    losses = []
    for _ in range(30):
        opt.zero_grad()
        loss = ce(fast_forward(model, x, precision), y)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5]), losses


def test_bf16_only_where_the_cpu_has_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import cell.scoring.inference as inference

    monkeypatch.setattr(inference, "cpu_support", lambda: CpuSupport(amx_bf16=False, avx512_bf16=False))
    assert resolve_precision("auto") == "fp32"
    assert TrainOptions(dataset="d", out="o").resolved_precision() == "fp32"
    monkeypatch.setattr(inference, "cpu_support", lambda: CpuSupport(amx_bf16=False, avx512_bf16=True))
    assert resolve_precision("auto") == "bf16"
    assert resolve_precision("fp32") == "fp32"
    assert TrainOptions(dataset="d", out="o", engine="reference").resolved_precision() == "fp32"
    assert TrainOptions(dataset="d", out="o", model="gpd3").resolved_precision() == "fp32"
    with pytest.raises(ValueError, match="precision must be one of auto, fp32, bf16, got 'fp16'"):
        resolve_precision("fp16")
    from cell.errors import UserError

    with pytest.raises(UserError, match="--precision bf16 needs --engine fast"):
        TrainOptions(dataset="d", out="o", engine="reference", precision="bf16").check()
    with pytest.raises(UserError, match="--engine must be fast or reference, got 'gpu'"):
        TrainOptions(dataset="d", out="o", engine="gpu").check()


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_argmax_kernel_equals_torch_max_with_ties(dtype: torch.dtype, threads: int) -> None:
    """The same indices as torch.max on any number of threads (the crops are split over torch's
    thread count), channels few and many (1024: the vectorised loop)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for crops, channels in ((5, 33), (7, 1024)):
            g = torch.Generator().manual_seed(channels)
            h = torch.randn(crops, 40, channels, generator=g)
            h[:, 20:] = h[:, :20]  # every maximum tied with a later point: the first one wins
            h[0, :, 0] = -0.0
            h[1, :, 1] = -3.0  # all negative, equal
            h[2, 30:, 2] = 1e6  # the last points hold the maximum
            h = h.to(dtype)
            top, idx = argmax_points(h)
            ref_top, ref_idx = h.max(dim=1)
            assert torch.equal(top, ref_top) and torch.equal(idx, ref_idx)
    finally:
        torch.set_num_threads(before)


def test_pooled_gradient_kernel_equals_dense_products() -> None:
    g = torch.Generator().manual_seed(1)
    crops, n, k, c = 3, 10, 6, 7
    x, w = torch.randn(crops * n, k, generator=g), torch.randn(c, k, generator=g)
    idx = torch.randint(0, n, (crops, c), generator=g)
    up = torch.randn(crops, c, generator=g)
    dense = torch.zeros(crops * n, c)  # the upstream gradient of h = x W^T, nonzero at the pooled rows
    for b in range(crops):
        for j in range(c):
            dense[b * n + idx[b, j], j] += up[b, j]
    d_x = torch.ones(crops * n, k)
    d_w = pooled_grads(x, w, idx, up, d_x)
    torch.testing.assert_close(d_w, dense.t() @ x)
    torch.testing.assert_close(d_x, 1.0 + dense @ w)


def test_loader_batches_equal_inline_ones_and_pass_errors_on() -> None:
    from cell.training.data import Split

    rng0 = np.random.default_rng(0)
    split = Split(rng0.uniform(0, 0.01, (50, 20, 3)).astype(np.float32), rng0.integers(0, 2, 50), np.zeros(50))
    order = rng0.permutation(50)
    kw = dict(points=8, augment=True, max_offset=0.01, model="pointnetgpd")
    inline = list(BatchLoader(split, order, 16, np.random.default_rng(5), ahead=0, **kw))  # type: ignore[arg-type]
    ahead = list(BatchLoader(split, order, 16, np.random.default_rng(5), ahead=2, **kw))  # type: ignore[arg-type]
    assert len(inline) == len(ahead) == 3  # the partial batch is dropped
    for (a, ya), (b, yb) in zip(inline, ahead, strict=True):
        assert torch.equal(a, b) and torch.equal(ya, yb)
    bad = Split(split.crops, split.labels[:10], split.object_index)  # labels shorter than the rows
    with pytest.raises(IndexError):
        list(BatchLoader(bad, order, 16, np.random.default_rng(5), ahead=2, **kw))  # type: ignore[arg-type]


@pytest.mark.slow
def test_interrupted_run_resumed_equals_uninterrupted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import cell.training.train as tr

    ds = write_synthetic_dataset(tmp_path / "ds", grasps_per_object=30, objects=4, points=96)

    def opts(out: str) -> TrainOptions:
        return TrainOptions(
            dataset=str(ds), out=str(tmp_path / out), points=48, epochs=3, batch_size=16, lr=1e-3, lr_step=1,
            progress=False, threads=1,
        )  # fmt: skip

    train(opts("a"))
    real_plot = tr.write_plot

    def interrupt(out: Path, history: list, title: str) -> None:
        real_plot(out, history, title)
        raise KeyboardInterrupt  # after epoch 1's checkpoint: the machine goes away

    monkeypatch.setattr(tr, "write_plot", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train(opts("b"))
    assert torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["epoch"] == 1
    monkeypatch.setattr(tr, "write_plot", real_plot)
    train(opts("b"))  # picks up model, optimizer, scheduler and epoch; the epoch's RNG from (seed, epoch)
    a = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 3
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert a["scheduler"] == b["scheduler"]
    for sa, sb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values(), strict=True):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    ha = list(csv.DictReader((tmp_path / "a" / "history.csv").open()))
    hb = list(csv.DictReader((tmp_path / "b" / "history.csv").open()))
    for ra, rb in zip(ha, hb, strict=True):
        assert (ra["train_loss"], ra["test_acc"], ra["lr"]) == (rb["train_loss"], rb["test_acc"], rb["lr"])


def test_cli_resume_needs_a_checkpoint_and_excludes_restart(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cell.cli import app

    ds = write_synthetic_dataset(tmp_path / "ds", grasps_per_object=4, objects=2, points=16)
    base = ["train", "--dataset", str(ds), "--out", str(tmp_path / "run")]
    r = CliRunner().invoke(app, [*base, "--resume"])
    assert "--resume: " in str(r.exception) and "checkpoint.pt does not exist" in str(r.exception)
    r = CliRunner().invoke(app, [*base, "--resume", "--restart"])
    assert "--resume and --restart exclude each other" in str(r.exception)
    r = CliRunner().invoke(app, [*base, "--precision", "fp16"])
    assert "--precision must be auto, fp32 or bf16, got 'fp16'" in str(r.exception)


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_product_and_argmax_in_groups_equal_the_whole_product(dtype: torch.dtype, threads: int) -> None:
    """``mm_argmax_points`` (a few crops per group, the groups on torch's threads) gives the maxima
    and first indices of the whole product. Small integers make every product exact, whatever
    the blocking, and tie often: the first point must win in every group."""
    from cell.training.pool_kernel import CHUNK_ROWS, mm_argmax_points

    g = torch.Generator().manual_seed(threads)
    crops, n = 7, 300  # groups of CHUNK_ROWS // 300 crops: the last one shorter
    assert crops % max(1, CHUNK_ROWS // n)
    x = torch.randint(-3, 4, (crops * n, 16), generator=g).to(dtype).requires_grad_(True)
    wt = torch.randint(-3, 4, (16, 40), generator=g).to(dtype)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.no_grad():  # as in the autograd function's forward
            top, idx = mm_argmax_points(x, wt, crops)
            ref_top, ref_idx = (x @ wt).view(crops, n, -1).max(dim=1)
        assert torch.get_num_threads() == threads  # torch's own count is given back
    finally:
        torch.set_num_threads(before)
    assert torch.equal(top, ref_top) and torch.equal(idx, ref_idx)
    assert not top.requires_grad
