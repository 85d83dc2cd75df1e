"""Filter pruning: drop channels whose batch-norm scale is at or below t,
keep coupled channels together, round widths up to a multiple of 8, and build
the smaller network with the surviving weights copied in.

Coupling comes from the layouts the layers carry (see `layers.py`): convs
whose outputs are added share a group and so one channel set (a channel lives
while any member's |γ| > t); concats are layouts of several groups, so a
consumer's input channels are the concatenated survivors of each; the C2f
halves are separate convs, so a split couples nothing.
"""

from __future__ import annotations

import math
from typing import Protocol

import torch
from torch import nn

from .capacity import THRESHOLD, group_members
from .layers import Conv, convs


class Prunable(Protocol):
    widths: dict[str, int]

    def rebuild(self, widths: dict[str, int]) -> nn.Module: ...


class PruneError(Exception):
    """The network does not have the structure pruning relies on."""


def round_up8(alive: int, width: int) -> int:
    """Survivors rounded up to a multiple of 8, at least 8, at most `width`."""
    return min(width, max(8, math.ceil(alive / 8) * 8))


def plan(model: nn.Module, t: float = THRESHOLD) -> dict[str, torch.Tensor]:
    """Kept channel indices (ascending) per prunable group.  Rounding up
    re-admits the largest-|γ| pruned channels."""
    widths: dict[str, int] = model.widths
    keep = {}
    for g, members in group_members(model).items():
        scores = []
        for m in members:
            if m.bn is None:
                raise PruneError(f"group {g} member without batch norm")
            scores.append(m.bn.weight.detach().abs())
        score = torch.stack(scores).amax(0)
        alive = int((score > t).sum())
        k = round_up8(alive, widths[g])
        keep[g] = torch.topk(score, k).indices.sort().values
    return keep


def _in_index(layout: tuple[str, ...], widths: dict[str, int], keep: dict[str, torch.Tensor]) -> torch.Tensor:
    parts = []
    offset = 0
    for g in layout:
        idx = keep.get(g, torch.arange(widths[g]))
        parts.append(idx + offset)
        offset += widths[g]
    return torch.cat(parts)


@torch.no_grad()
def copy_weights(src: nn.Module, dst: nn.Module, keep: dict[str, torch.Tensor]) -> None:
    """Copy the kept slice of every conv and batch norm of `src` into `dst`."""
    widths: dict[str, int] = src.widths
    a = convs(src)
    b = convs(dst)
    if [n for n, _ in a] != [n for n, _ in b]:
        raise PruneError("rebuilt network has other layers")
    covered = set()
    for (name, old), (_, new) in zip(a, b, strict=True):
        out_idx = keep.get(old.out_group, torch.arange(old.conv.out_channels))
        in_idx = _in_index(old.in_layout, widths, keep)
        _copy_conv(old, new, out_idx, in_idx)
        covered.update(f"{name}.{k}" for k, _ in new.named_parameters())
    # Modules that pruning leaves whole (EMA) are copied as they are.
    src_mods = dict(src.named_modules())
    for name, mod in dst.named_modules():
        if getattr(mod, "copy_whole", False):
            mod.load_state_dict(src_mods[name].state_dict())
            covered.update(f"{name}.{k}" for k, _ in mod.named_parameters())
    rest = [n for n, _ in dst.named_parameters() if n not in covered]
    if rest:
        raise PruneError(f"parameters outside layout-carrying convs: {rest[:3]}")


def _copy_conv(old: Conv, new: Conv, out_idx: torch.Tensor, in_idx: torch.Tensor) -> None:
    # A depthwise conv's input channels are its output channels.
    w = old.conv.weight[out_idx] if old.conv.groups > 1 else old.conv.weight[out_idx][:, in_idx]
    if w.shape != new.conv.weight.shape:
        raise PruneError(f"shape {tuple(w.shape)} != {tuple(new.conv.weight.shape)}")
    new.conv.weight.copy_(w)
    if old.conv.bias is not None and new.conv.bias is not None:
        new.conv.bias.copy_(old.conv.bias[out_idx])
    if old.bn is not None and new.bn is not None:
        new.bn.weight.copy_(old.bn.weight[out_idx])
        new.bn.bias.copy_(old.bn.bias[out_idx])
        rm, rv = old.bn.running_mean, old.bn.running_var
        if rm is not None and rv is not None and new.bn.running_mean is not None and new.bn.running_var is not None:
            new.bn.running_mean.copy_(rm[out_idx])
            new.bn.running_var.copy_(rv[out_idx])


@torch.no_grad()
def fold_removed(src: nn.Module, dst: nn.Module, keep: dict[str, torch.Tensor], imgsz: int) -> None:
    """Fold the constant output of removed channels into their consumers.

    A channel whose scale is (near) zero outputs the constant act(β) (sums
    of such constants through residuals, pools and upsampling), whatever the
    image.  Its contribution to each consumer conv is then a per-output
    constant, moved into the consumer's BN running mean (or its bias): exact
    away from the borders of a 3x3 conv's zero padding."""
    inputs: dict[str, torch.Tensor] = {}
    hooks = []
    for name, mod in convs(src):

        def hook(_m: nn.Module, inp: tuple[torch.Tensor, ...], _o: torch.Tensor, name: str = name) -> None:
            inputs[name] = inp[0]

        hooks.append(mod.register_forward_hook(hook))
    was_training = src.training
    src.eval()
    try:
        dev = next(src.parameters()).device
        src(torch.zeros(1, 3, imgsz, imgsz, device=dev))
    finally:
        for h in hooks:
            h.remove()
        src.train(was_training)
    widths: dict[str, int] = src.widths
    dst_convs = dict(convs(dst))
    for name, old in convs(src):
        if old.conv.groups > 1:
            continue
        x = inputs[name]
        kept = torch.zeros(x.shape[1], dtype=torch.bool)
        kept[_in_index(old.in_layout, widths, keep)] = True
        removed = (~kept).nonzero().flatten()
        if removed.numel() == 0:
            continue
        # The removed channels are constant maps: read them at the centre.
        v = x[0, removed, x.shape[2] // 2, x.shape[3] // 2]
        delta = old.conv.weight[:, removed].sum((2, 3)) @ v
        out_idx = keep.get(old.out_group, torch.arange(old.conv.out_channels))
        new = dst_convs[name]
        if new.bn is not None and new.bn.running_mean is not None:
            new.bn.running_mean -= delta[out_idx]
        elif new.conv.bias is not None:
            new.conv.bias += delta[out_idx]


def prune(
    model: nn.Module, t: float = THRESHOLD, imgsz: int | None = None
) -> tuple[nn.Module, dict[str, torch.Tensor]]:
    """The pruned network (a new, smaller module) and the kept indices.  With
    `imgsz`, the removed channels' constant outputs are folded into their
    consumers (see `fold_removed`)."""
    keep = plan(model, t)
    widths = dict(model.widths)
    widths.update({g: int(idx.numel()) for g, idx in keep.items()})
    new = model.rebuild(widths)
    copy_weights(model, new, keep)
    if imgsz is not None:
        fold_removed(model, new, keep, imgsz)
    new.train(model.training)
    return new, keep
