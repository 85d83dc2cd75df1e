import pytest
import torch
from toynet import ToyNet

from halo_train.capacity import group_members, layer_costs
from halo_train.prune import plan, prune, round_up8
from halo_train.student import Student, StudentConfig, num_anchors


@pytest.mark.parametrize(
    ("alive", "width", "want"),
    [
        (0, 64, 8),
        (1, 64, 8),
        (8, 64, 8),
        (9, 64, 16),
        (17, 64, 24),
        (63, 64, 64),
        (64, 64, 64),
        (5, 4, 4),
        (20, 24, 24),
    ],
)
def test_round_up_to_multiple_of_eight(alive, width, want):
    assert round_up8(alive, width) == want


def silence(conv, channels):
    """γ = β = 0: the channel outputs SiLU(0) = 0, so removing it is exact."""
    with torch.no_grad():
        conv.bn.weight[channels] = 0.0
        conv.bn.bias[channels] = 0.0


def test_prune_toy_net_keeps_coupling_and_function():
    torch.manual_seed(0)
    net = ToyNet(base=(32, 16, 16)).eval()
    # Group a (residual): c1 drops 0..15, c3 drops 0..11: union keeps 20 -> 24.
    silence(net.c1, list(range(16)))
    silence(net.c3, list(range(12)))
    # Group b: 5 of 16 alive -> 8.  Group c: 16 alive stays 16.
    silence(net.c2, list(range(11)))
    x = torch.randn(2, 3, 16, 16)
    with torch.no_grad():
        want = net(x)
    small, keep = prune(net)
    assert small.widths["a"] == 24 and small.widths["b"] == 8 and small.widths["c"] == 16
    assert small.c1.conv.weight.shape == (24, 3, 3, 3)
    assert small.c3.conv.weight.shape == (24, 8, 3, 3)
    assert small.c4.conv.weight.shape == (16, 32, 1, 1)
    # Both members of the residual group keep one channel set.
    assert set(range(12, 32)) <= set(keep["a"].tolist())
    assert set(range(11, 16)) <= set(keep["b"].tolist())
    with torch.no_grad():
        got = small.eval()(x)
    assert got.shape == want.shape == (2, 2, 8, 8)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    assert sum(c.flops for c in layer_costs(small, 16)) < sum(c.flops for c in layer_costs(net, 16))


def test_prune_real_student_at_small_width():
    torch.manual_seed(1)
    cfg = StudentConfig(width=0.125, depth=0.33, imgsz=64)
    net = Student(cfg).eval()
    gen = torch.Generator().manual_seed(2)
    # Silence a random ~60 % of every group in all its members (residuals too).
    for members in group_members(net).values():
        width = members[0].bn.weight.numel()
        dead = torch.randperm(width, generator=gen)[: int(width * 0.6)].tolist()
        for m in members:
            silence(m, dead)
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        want_boxes, want_logits = net(x)
    widths_before = dict(net.widths)
    small, keep = prune(net)
    for g, idx in keep.items():
        w = small.widths[g]
        assert w == idx.numel()
        assert w % 8 == 0 or w == widths_before[g]
        assert w <= widths_before[g]
    assert any(small.widths[g] < widths_before[g] for g in keep)
    with torch.no_grad():
        boxes, logits = small.eval()(x)
    n = num_anchors(64)
    assert boxes.shape == (2, n, 4) and logits.shape == (2, n, cfg.nc)
    torch.testing.assert_close(boxes, want_boxes, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(logits, want_logits, atol=1e-4, rtol=1e-4)
    f_small = sum(c.flops for c in layer_costs(small, 64))
    f_big = sum(c.flops for c in layer_costs(net, 64))
    assert f_small < 0.8 * f_big


def test_plan_keeps_everything_when_nothing_is_small():
    net = Student(StudentConfig(width=0.125, imgsz=64))
    keep = plan(net)
    assert all(idx.numel() == net.widths[g] for g, idx in keep.items())


def silence_scale_only(conv, channels):
    """γ = 0, β kept: the channel outputs the constant SiLU(β)."""
    with torch.no_grad():
        conv.bn.weight[channels] = 0.0
        conv.bn.bias[channels] = torch.linspace(-1.0, 1.5, len(channels))


def test_fold_makes_removal_of_constant_channels_exact_through_1x1_consumers():
    torch.manual_seed(6)
    net = ToyNet(base=(32, 16, 16)).eval()
    # Group c feeds only the 1x1 output conv: folding is exact there.
    silence_scale_only(net.c4, list(range(8)))
    x = torch.randn(2, 3, 16, 16)
    with torch.no_grad():
        want = net(x)
        plain = prune(net)[0].eval()(x)
        folded = prune(net, imgsz=16)[0].eval()(x)
    assert (plain - want).abs().max() > 1e-2
    torch.testing.assert_close(folded, want, atol=1e-5, rtol=1e-5)


def test_fold_brings_pruned_student_close_to_parent():
    torch.manual_seed(7)
    net = Student(StudentConfig(width=0.125, imgsz=64)).eval()
    gen = torch.Generator().manual_seed(8)
    for members in group_members(net).values():
        width = members[0].bn.weight.numel()
        dead = torch.randperm(width, generator=gen)[: int(width * 0.6)].tolist()
        for m in members:
            silence_scale_only(m, dead)
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        _, want = net(x)
        _, plain = prune(net)[0].eval()(x)
        _, folded = prune(net, imgsz=64)[0].eval()(x)
    err_plain = float((plain - want).abs().mean())
    err_folded = float((folded - want).abs().mean())
    # Only the 3x3 convs' borders remain inexact.
    assert err_folded < 0.25 * err_plain
