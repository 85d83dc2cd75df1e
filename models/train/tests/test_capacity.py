import pytest
import torch
from toynet import ToyNet

from halo_train.capacity import THRESHOLD, PruneLoss, StickyPruning, layer_costs, pruned_capacity, theta


def kill(bn, channels):
    with torch.no_grad():
        bn.weight[channels] = 0.0


def test_per_layer_costs_match_hand_counts():
    net = ToyNet()
    costs = {c.name: c for c in layer_costs(net, 8)}
    # Every output map is 4x4 = 16 positions; FLOPs = 2 * k*k * C_in * C_out * 16.
    assert costs["c1"].flops == 2 * 9 * 3 * 16 * 16 == 13824
    assert costs["c1"].params == 9 * 3 * 16 == 432
    assert costs["c2"].flops == 2 * 1 * 16 * 8 * 16 == 4096
    assert costs["c2"].params == 128
    assert costs["c3"].flops == 2 * 9 * 8 * 16 * 16 == 36864
    assert costs["c3"].params == 1152
    assert costs["c4"].flops == 2 * 1 * 24 * 8 * 16 == 6144
    assert costs["c4"].params == 192
    assert costs["out"].flops == 2 * 8 * 2 * 16 == 512
    assert costs["out"].params == 16
    assert sum(c.flops for c in costs.values()) == 61440
    assert sum(c.params for c in costs.values()) == 1920


def pruned_state():
    net = ToyNet()
    kill(net.c2.bn, [0, 1, 2, 3])  # b: 4 of 8 alive
    kill(net.c1.bn, list(range(8)))  # a: c1 drops 0..7 ...
    kill(net.c3.bn, [0, 1, 2, 3])  # ... c3 keeps 4..7, so the union keeps 12 of 16
    kill(net.c4.bn, [0, 1])  # c: 6 of 8 alive
    return net


def test_pruned_capacity_matches_hand_computed_expression():
    net = pruned_state()
    costs = layer_costs(net, 8)
    f, p = pruned_capacity(net, costs)
    # shares: a 12/16, b 4/8, c 6/8, cat[a, b] 16/24, image and output 1.
    f_hand = 13824 * 1 * 0.75 + 4096 * 0.75 * 0.5 + 36864 * 0.5 * 0.75 + 6144 * (16 / 24) * 0.75 + 512 * 0.75 * 1
    p_hand = 432 * 0.75 + 128 * 0.375 + 1152 * 0.375 + 192 * (16 / 24) * 0.75 + 16 * 0.75
    assert f_hand == 29184 and p_hand == 912
    assert float(f.detach()) == pytest.approx(f_hand)
    assert float(p.detach()) == pytest.approx(p_hand)


def test_alpha_makes_start_loss_eight_and_loss_follows_formula():
    net = ToyNet()
    loss = PruneLoss(net, 8, removal=0.5)
    # Unpruned: ((1 - 0.5))^2 + ((1 - 0.5))^2 = 0.5, so alpha = 16.
    assert loss.alpha == pytest.approx(16.0)
    assert float(loss(net).detach()) == pytest.approx(8.0)
    net2 = pruned_state()
    loss2 = PruneLoss(ToyNet(), 8, removal=0.5)
    # F and P shares are both 29184/61440 = 912/1920 = 0.475.
    assert float(loss2.raw(net2).detach()) == pytest.approx(2 * (0.475 - 0.5) ** 2)
    assert float(loss2(net2).detach()) == pytest.approx(16.0 * 2 * 0.025**2)


def test_theta_forward_and_straight_through_gradient():
    gamma = torch.tensor([0.5, 1e-5, -0.3, -1e-5, 2e-4, THRESHOLD], requires_grad=True)
    th = theta(gamma)
    assert th.tolist() == [1.0, 0.0, 1.0, 0.0, 1.0, 0.0]
    th.sum().backward()
    # dθ/dγ = 1 if γ > t else -1 (as specified, also for large negative γ).
    assert gamma.grad.tolist() == [1.0, -1.0, -1.0, -1.0, 1.0, -1.0]


def test_capacity_gradient_reaches_scales_by_hand():
    net = pruned_state()
    costs = layer_costs(net, 8)
    f, _ = pruned_capacity(net, costs)
    f.backward()
    g = net.c2.bn.weight.grad
    # b feeds the output of c2, the input of c3 and a third of c4's input:
    # dF/dθ_b = 4096*0.75/8 + 36864*0.75/8 + 6144*0.75/24 = 4032.
    assert g[4].item() == pytest.approx(4032.0)  # alive: STE slope +1
    assert g[0].item() == pytest.approx(-4032.0)  # pruned (γ=0 <= t): slope -1


def test_residual_group_members_get_gradient_while_both_alive():
    net = ToyNet()
    f, _ = pruned_capacity(net, layer_costs(net, 8))
    f.backward()
    # Group a is the union of c1 and c3; both alive must still feel the push.
    assert float(net.c1.bn.weight.grad.abs().min()) > 0
    assert float(net.c3.bn.weight.grad.abs().min()) > 0


def test_sparsity_on_prune_loss_alone_reaches_target():
    torch.manual_seed(0)
    net = ToyNet(base=(32, 16, 16))
    convs = (net.c1, net.c2, net.c3, net.c4)
    with torch.no_grad():
        for m in convs:
            m.bn.weight.uniform_(0.0, 0.02)
    loss = PruneLoss(net, 8, removal=0.4)
    sticky = StickyPruning(net)
    opt = torch.optim.SGD([m.bn.weight for m in convs], lr=1e-3)
    for _ in range(200):
        value = loss(net)
        opt.zero_grad()
        value.backward()
        opt.step()
        sticky.after_step()
    f_share, p_share = loss.reached(net)
    assert 0.55 <= f_share <= 0.62 and 0.55 <= p_share <= 0.62
    # Held scales really are zero, so pruning at |γ| <= t removes them.
    assert int(sum((m.bn.weight == 0).sum() for m in convs)) > 0
