"""FLOPs and parameter counting per conv layer, and the target-capacity
pruning loss.

Conventions: F_l counts 2 FLOPs per multiply-accumulate of conv layer l
(k_h * k_w * C_in/groups * C_out * H_out * W_out MACs); P_l counts the conv
weights only.  Both then scale exactly with the fraction of kept input and
output channels, which is what the pruned-capacity expression assumes.  Pools,
upsampling, additions, batch norm and activations are not counted: they are
a few percent of a conv net's cost and are not what pruning removes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .layers import FIXED, IMAGE, Conv, convs

# Scales at or below this magnitude mark a channel as pruned.
THRESHOLD = 1e-4
# α is set so that α · Loss_prune starts at this value.
START_LOSS = 8.0


@dataclass(frozen=True)
class LayerCost:
    name: str
    flops: int
    params: int
    in_layout: tuple[str, ...]
    out_group: str


def layer_costs(model: nn.Module, imgsz: int) -> list[LayerCost]:
    """F_l and P_l of every layout-carrying conv, from one forward pass."""
    shapes: dict[str, torch.Size] = {}
    hooks = []
    layers = convs(model)
    for name, mod in layers:

        def hook(_m: nn.Module, _i: object, out: torch.Tensor, name: str = name) -> None:
            shapes[name] = out.shape

        hooks.append(mod.register_forward_hook(hook))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            dev = next(model.parameters()).device
            model(torch.zeros(1, 3, imgsz, imgsz, device=dev))
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    costs = []
    for name, mod in layers:
        w = mod.conv.weight
        c_out, c_in_g, kh, kw = w.shape
        _, _, ho, wo = shapes[name]
        params = c_out * c_in_g * kh * kw
        costs.append(LayerCost(name, 2 * params * ho * wo, params, mod.in_layout, mod.out_group))
    return costs


def count_params(model: nn.Module) -> int:
    """All trainable parameters (conv, bias, batch norm), for reports."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


class Theta(torch.autograd.Function):
    """θ(γ) = 1 if |γ| > t else 0, with the straight-through gradient
    ∂θ/∂γ = 1 if γ > t else −1."""

    @staticmethod
    def forward(ctx: torch.autograd.function.FunctionCtx, gamma: torch.Tensor, t: float) -> torch.Tensor:  # type: ignore[override]
        ctx.save_for_backward(gamma)
        ctx.t = t  # type: ignore[attr-defined]
        return (gamma.abs() > t).to(gamma.dtype)

    @staticmethod
    def backward(ctx: torch.autograd.function.FunctionCtx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:  # type: ignore[override]
        (gamma,) = ctx.saved_tensors  # type: ignore[attr-defined]
        t = ctx.t  # type: ignore[attr-defined]
        sign = torch.where(gamma > t, torch.ones_like(gamma), -torch.ones_like(gamma))
        return grad * sign, None


def theta(gamma: torch.Tensor, t: float = THRESHOLD) -> torch.Tensor:
    out = Theta.apply(gamma, t)
    assert isinstance(out, torch.Tensor)
    return out


def group_members(model: nn.Module) -> dict[str, list[Conv]]:
    """Batch-normed convs per prunable group; several members mean their
    outputs are added, so a channel lives while any member keeps it.  Frozen
    groups are left out: they count as fully kept and are never pruned."""
    groups: dict[str, list[Conv]] = {}
    frozen = getattr(model, "frozen", frozenset())
    for _, mod in convs(model):
        if mod.bn is not None and mod.out_group not in (IMAGE, FIXED) and mod.out_group not in frozen:
            groups.setdefault(mod.out_group, []).append(mod)
    return groups


def group_theta(members: list[Conv], t: float = THRESHOLD) -> torch.Tensor:
    """Per-channel keep indicator of a group: the union of its members'.

    For several members the value is the hard union, and the gradient is that
    of the members' mean (straight-through again): the product form of a
    union has zero gradient while two members are alive, which would leave
    residual groups out of the sparsity push altogether."""
    thetas = []
    for m in members:
        if m.bn is None:
            raise ValueError(f"group {m.out_group} member without batch norm")
        thetas.append(theta(m.bn.weight, t))
    if len(thetas) == 1:
        return thetas[0]
    stacked = torch.stack(thetas)
    union = stacked.amax(0).detach()
    mean = stacked.mean(0)
    return union + (mean - mean.detach())


def pruned_capacity(
    model: nn.Module, costs: list[LayerCost], t: float = THRESHOLD
) -> tuple[torch.Tensor, torch.Tensor]:
    """F_pruned and P_pruned: Σ_l F_l · (kept share of inputs) · (kept share of
    outputs), differentiable in the batch-norm scales through θ."""
    widths: dict[str, int] = model.widths
    kept: dict[str, torch.Tensor] = {}
    for g, members in group_members(model).items():
        kept[g] = group_theta(members, t).sum()

    def share(layout: tuple[str, ...]) -> torch.Tensor:
        total = sum(widths[g] for g in layout)
        alive = torch.zeros(())
        for g in layout:
            alive = alive + kept.get(g, torch.tensor(float(widths[g])))
        return alive / total

    f = torch.zeros(())
    p = torch.zeros(())
    for c in costs:
        s_in = share(c.in_layout)
        s_out = torch.ones(()) if c.out_group == FIXED else share((c.out_group,))
        f = f + c.flops * s_in * s_out
        p = p + c.params * s_in * s_out
    return f, p


class PruneLoss:
    """α · (((F_pruned − F_target)/F_base)² + ((P_pruned − P_target)/P_base)²)
    for a target that removes `removal` of the parent's FLOPs and params."""

    def __init__(self, model: nn.Module, imgsz: int, removal: float, t: float = THRESHOLD) -> None:
        if not 0.0 <= removal < 1.0:
            raise ValueError(f"removal {removal} outside [0, 1)")
        self.t = t
        self.costs = layer_costs(model, imgsz)
        self.f_base = float(sum(c.flops for c in self.costs))
        self.p_base = float(sum(c.params for c in self.costs))
        self.f_target = (1.0 - removal) * self.f_base
        self.p_target = (1.0 - removal) * self.p_base
        start = float(self.raw(model).detach())
        # With nothing to remove the loss is zero and stays inert.
        self.alpha = START_LOSS / start if start > 0 else 0.0

    def raw(self, model: nn.Module) -> torch.Tensor:
        f, p = pruned_capacity(model, self.costs, self.t)
        return ((f - self.f_target) / self.f_base) ** 2 + ((p - self.p_target) / self.p_base) ** 2

    def __call__(self, model: nn.Module) -> torch.Tensor:
        return self.alpha * self.raw(model)

    def reached(self, model: nn.Module) -> tuple[float, float]:
        """Current F_pruned / F_base and P_pruned / P_base."""
        with torch.no_grad():
            f, p = pruned_capacity(model, self.costs, self.t)
        return float(f) / self.f_base, float(p) / self.p_base


class StickyPruning:
    """Keeps a scale at zero once it has fallen to |γ| <= t (or jumped across
    zero in one step) during sparsity training.

    Why: with the specified slope (−1 for γ <= t) a pruned scale is pushed
    back up while capacity is above target, and an SGD step larger than t
    lands below −t, where θ is 1 again; scales then hover around t and the
    counted capacity stalls well above target.  Zeroing them after each step
    makes the decision stick; θ and its gradient are unchanged."""

    def __init__(self, model: nn.Module, t: float = THRESHOLD) -> None:
        self.t = t
        self.scales = [m.bn.weight for ms in group_members(model).values() for m in ms if m.bn is not None]
        self.dead = [torch.zeros_like(g, dtype=torch.bool) for g in self.scales]
        self.prev = [g.detach().clone() for g in self.scales]

    @torch.no_grad()
    def after_step(self) -> int:
        """Apply after `optimizer.step()`; returns how many scales are held at zero."""
        held = 0
        for g, dead, prev in zip(self.scales, self.dead, self.prev, strict=True):
            jumped = (torch.sign(g) != torch.sign(prev)) & (prev.abs() > self.t)
            dead |= (g.abs() <= self.t) | jumped
            g[dead] = 0.0
            prev.copy_(g)
            held += int(dead.sum())
        return held
