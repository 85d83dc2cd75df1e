import json
import math

import numpy as np
import pytest
import torch

from halo_train.capacity import PruneLoss
from halo_train.data import DatasetError, YoloDataset, collate, read_labels
from halo_train.loss import assign
from halo_train.metrics import evaluate, postprocess
from halo_train.student import Student, StudentConfig, anchors
from halo_train.synthetic import make_synthetic
from halo_train.train import load_checkpoint, main, make_optimizer, train_step

NC = 7


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return make_synthetic(tmp_path_factory.mktemp("tiny"), n=4, size=80, nc=NC, seed=0)


def test_loader_reads_yolo_txt(tiny):
    data = YoloDataset(tiny, 64, NC, augment=False)
    img, t = data[0]
    assert img.shape == (3, 64, 64) and 0.0 <= float(img.min()) and float(img.max()) <= 1.0
    raw = read_labels(tiny / "labels" / "0000.txt", NC)
    assert t.shape == (len(raw), 5)
    # Square source, no augmentation: the box scales by 64/80.
    np.testing.assert_allclose(t[:, 1].numpy(), (raw[:, 1] - raw[:, 3] / 2) * 64, atol=1e-3)
    images, targets = collate([data[0], data[1]])
    assert images.shape == (2, 3, 64, 64) and len(targets) == 2


def test_loader_rejects_bad_class(tmp_path):
    (tmp_path / "l.txt").write_text("9 0.5 0.5 0.1 0.1\n")
    with pytest.raises(DatasetError):
        read_labels(tmp_path / "l.txt", NC)


def test_assignment_gives_every_box_a_positive():
    points, strides = anchors(64)
    gt = torch.tensor([[10.0, 10.0, 14.0, 13.0], [5.0, 5.0, 60.0, 60.0]])
    fg, idx = assign(points, strides, gt, 64)
    assert set(idx[fg].tolist()) == {0, 1}


def test_one_training_step_with_pruning_loss(tiny):
    torch.manual_seed(0)
    model = Student(StudentConfig(width=0.125, imgsz=64))
    data = YoloDataset(tiny, 64, NC, augment=True)
    images, targets = collate([data[i] for i in range(4)])
    opt = make_optimizer(model, lr=0.01)
    prune_loss = PruneLoss(model, 64, removal=0.3)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    parts = train_step(model, images, targets, opt, prune_loss)
    assert math.isfinite(parts["loss"]) and parts["pos"] > 0
    assert parts["prune"] == pytest.approx(8.0)
    changed = [k for k, v in model.state_dict().items() if v.dtype.is_floating_point and not torch.equal(v, before[k])]
    assert "b0.bn.weight" in changed and "head.cls.0.2.conv.bias" in changed
    # The pruning loss pushes every live scale down (STE slope +1, capacity above target).
    assert float(model.b0.bn.weight.detach().mean()) < 1.0


def test_gamma_lr_mult_speeds_up_batch_norm_scales_only(tiny):
    data = YoloDataset(tiny, 64, NC, augment=False)
    images, targets = collate([data[i] for i in range(2)])
    moved = {}
    for mult in (1.0, 5.0):
        torch.manual_seed(0)
        model = Student(StudentConfig(width=0.125, imgsz=64))
        opt = make_optimizer(model, lr=0.01, gamma_lr_mult=mult)
        assert [g["lr_mult"] for g in opt.param_groups] == [1.0, 1.0, mult]
        fast = {id(q) for q in opt.param_groups[2]["params"]}
        assert all(n.endswith("bn.weight") for n, p in model.named_parameters() if id(p) in fast)
        for g in opt.param_groups:
            g["lr"] = 0.01 * g["lr_mult"]
        before = model.b0.bn.weight.detach().clone(), model.b0.conv.weight.detach().clone()
        train_step(model, images, targets, opt, PruneLoss(model, 64, removal=0.3))
        moved[mult] = (
            float((model.b0.bn.weight.detach() - before[0]).abs().sum()),
            float((model.b0.conv.weight.detach() - before[1]).abs().sum()),
        )
    assert moved[5.0][0] == pytest.approx(5 * moved[1.0][0], rel=1e-3)
    assert moved[5.0][1] == pytest.approx(moved[1.0][1], rel=1e-3)


def test_map_perfect_and_shifted():
    gt = [torch.tensor([[0.0, 10, 10, 30, 30], [1.0, 40, 40, 60, 70]])]
    perfect = [torch.tensor([[10, 10, 30, 30, 0.9, 0.0], [40, 40, 60, 70, 0.8, 1.0]])]
    m = evaluate(perfect, gt, NC)
    assert m["map50"] == pytest.approx(1.0) and m["map50_95"] == pytest.approx(1.0)
    # Shifted by 4 px: IoU 16*20/(2*400-320) = 0.667 for class 0; class 1 exact.
    shifted = [torch.tensor([[14, 10, 34, 30, 0.9, 0.0], [40, 40, 60, 70, 0.8, 1.0]])]
    m = evaluate(shifted, gt, NC)
    assert m["map50"] == pytest.approx(1.0)
    # Class 0 counts at IoU 0.50..0.65 (4 of 10 thresholds), class 1 at all.
    assert m["map50_95"] == pytest.approx((0.4 + 1.0) / 2)


def test_postprocess_suppresses_duplicates():
    boxes = torch.tensor([[0.0, 0, 10, 10], [0.5, 0, 10.5, 10], [50, 50, 60, 60]])
    logits = torch.full((3, NC), -10.0)
    logits[:, 2] = torch.tensor([3.0, 2.0, 1.0])
    out = postprocess(boxes, logits, conf=0.1, iou=0.5)
    assert out.shape == (2, 6) and out[:, 5].tolist() == [2.0, 2.0]


def test_stages_checkpoint_resume_prune(tiny, tmp_path):
    common = ["--data", str(tiny), "--batch", "2", "--imgsz", "64", "--width", "0.125", "--epochs", "2"]
    # Uninterrupted parent run.
    assert main(["--stage", "parent", "--out", str(tmp_path / "a"), *common]) == 0
    # Same run stopped by the budget after its first step, then resumed.
    assert main(["--stage", "parent", "--out", str(tmp_path / "b"), "--time-budget-s", "0", *common]) == 0
    _, state = load_checkpoint(tmp_path / "b" / "last.pt")
    assert state["meta"]["step"] == 1 and not (tmp_path / "b" / "final.pt").exists()
    resume = ["--resume", str(tmp_path / "b" / "last.pt")]
    assert main(["--stage", "parent", "--out", str(tmp_path / "b"), *resume, *common]) == 0
    a, _ = load_checkpoint(tmp_path / "a" / "final.pt")
    b, _ = load_checkpoint(tmp_path / "b" / "final.pt")
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        torch.testing.assert_close(va, vb, msg=k)
    # Sparsity from the parent, then prune: the pruned checkpoint loads and runs.
    parent = str(tmp_path / "a" / "final.pt")
    sp = ["--stage", "sparsity", "--init", parent, "--removal", "0.5", "--out", str(tmp_path / "s"), *common[:-2]]
    sp += ["--epochs", "1"]
    assert main([*sp, "--val", str(tiny)]) == 0
    s_log = [json.loads(x) for x in (tmp_path / "s" / "log.jsonl").read_text().splitlines()]
    assert any("map50" in r and 0.0 <= r["map50_95"] <= r["map50"] <= 1.0 for r in s_log)
    assert s_log[-1]["f_share"] <= 1.0
    assert main(["--stage", "prune", "--init", str(tmp_path / "s" / "final.pt"), "--out", str(tmp_path / "p")]) == 0
    small, _ = load_checkpoint(tmp_path / "p" / "pruned.pt")
    boxes, logits = small.eval()(torch.zeros(1, 3, 64, 64))
    assert boxes.shape[1] == logits.shape[1] == 64 * 64 // 64 + 64 * 64 // 256 + 4
    lines = [json.loads(x) for x in (tmp_path / "p" / "log.jsonl").read_text().splitlines()]
    assert lines[-1]["after"]["gflops"] <= lines[-1]["before"]["gflops"]
    # Retrain the pruned network and export it.
    rt = ["--stage", "retrain", "--init", str(tmp_path / "p" / "pruned.pt"), "--out", str(tmp_path / "r")]
    assert main([*rt, *common[:-2], "--epochs", "1", "--export"]) == 0
    assert (tmp_path / "r" / "model.onnx").stat().st_size > 0
    assert main(["--stage", "export", "--init", str(tmp_path / "p" / "pruned.pt"), "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e" / "model.onnx").stat().st_size > 0
