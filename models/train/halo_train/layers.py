"""Building blocks that carry their channel layout, so pruning can slice them.

Every convolution records where its input channels come from (`in_layout`, a
tuple of channel-group names laid end to end, as a concat does) and which group
its output channels belong to (`out_group`).  Layers whose outputs are added
(residuals) share one group.  A network is rebuilt from a `{group: width}` map,
which is all pruning needs to produce a real smaller network.
"""

from __future__ import annotations

import torch
from torch import nn

# Group names that are never pruned: the image and the head's fixed outputs.
IMAGE = "img"
FIXED = "fixed"


class Widths:
    """Resolves group widths while a network is built, recording them."""

    def __init__(self, overrides: dict[str, int] | None = None) -> None:
        self.overrides = dict(overrides or {})
        self.widths: dict[str, int] = {IMAGE: 3}
        # Groups pruning must leave whole (see `light.py`).
        self.frozen: set[str] = set()

    def get(self, group: str, default: int) -> int:
        width = self.overrides.get(group, default)
        known = self.widths.get(group)
        if known is not None and known != width:
            raise ValueError(f"group {group} asked with two widths {known} and {width}")
        self.widths[group] = width
        return width

    def of(self, layout: tuple[str, ...]) -> int:
        return sum(self.widths[g] for g in layout)


class Conv(nn.Module):
    """Conv2d + BatchNorm + SiLU (or a plain biased conv for head outputs)."""

    def __init__(
        self,
        ws: Widths,
        in_layout: tuple[str, ...],
        out_group: str,
        default_out: int,
        k: int = 1,
        s: int = 1,
        bn: bool = True,
        fixed_out: int | None = None,
        act: bool = True,
        depthwise: bool = False,
    ) -> None:
        super().__init__()
        self.in_layout = tuple(in_layout)
        self.out_group = FIXED if fixed_out is not None else out_group
        c_in = ws.of(self.in_layout)
        c_out = fixed_out if fixed_out is not None else ws.get(out_group, default_out)
        if depthwise and c_in != c_out:
            raise ValueError(f"depthwise conv {out_group}: {c_in} in, {c_out} out")
        groups = c_in if depthwise else 1
        self.conv = nn.Conv2d(c_in, c_out, k, s, k // 2, groups=groups, bias=not bn)
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.03) if bn else None
        self.act = nn.SiLU() if bn and act else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv(x)
        if self.bn is not None:
            y = self.bn(y)
        if self.act is not None:
            y = self.act(y)
        return y


class Bottleneck(nn.Module):
    """Two 3x3 convs; with `shortcut` the output is added to the input, so the
    second conv's output shares the input's group."""

    def __init__(self, ws: Widths, name: str, group: str, c: int, shortcut: bool) -> None:
        super().__init__()
        self.add = shortcut
        self.cv1 = Conv(ws, (group,), f"{name}.cv1", c, 3)
        out = group if shortcut else f"{name}.cv2"
        self.cv2 = Conv(ws, (f"{name}.cv1",), out, c, 3)
        self.out_group = out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C2f(nn.Module):
    """CSP block with two halves and n bottlenecks whose outputs are all
    concatenated.  The halves are two convs rather than one conv split in two:
    the same function, but each half can then be pruned on its own."""

    def __init__(
        self,
        ws: Widths,
        name: str,
        in_layout: tuple[str, ...],
        c_out: int,
        n: int,
        shortcut: bool,
    ) -> None:
        super().__init__()
        c_half = max(8, c_out // 2)
        self.cv1a = Conv(ws, in_layout, f"{name}.a", c_half)
        self.cv1b = Conv(ws, in_layout, f"{name}.b", c_half)
        blocks = []
        group = f"{name}.b"
        layout = [f"{name}.a", group]
        for i in range(n):
            block = Bottleneck(ws, f"{name}.m{i}", group, c_half, shortcut)
            blocks.append(block)
            group = block.out_group
            layout.append(group)
        self.m = nn.ModuleList(blocks)
        self.cv2 = Conv(ws, tuple(layout), f"{name}.cv2", c_out)
        self.out_group = f"{name}.cv2"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ys = [self.cv1a(x), self.cv1b(x)]
        for block in self.m:
            ys.append(block(ys[-1]))
        return self.cv2(torch.cat(ys, 1))


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained 5x5 max-pools, concatenated."""

    def __init__(self, ws: Widths, name: str, in_layout: tuple[str, ...], c_out: int) -> None:
        super().__init__()
        c_mid = max(8, ws.of(in_layout) // 2)
        g = f"{name}.cv1"
        self.cv1 = Conv(ws, in_layout, g, c_mid)
        self.pool = nn.MaxPool2d(5, 1, 2)
        self.cv2 = Conv(ws, (g, g, g, g), f"{name}.cv2", c_out)
        self.out_group = f"{name}.cv2"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y0 = self.cv1(x)
        y1 = self.pool(y0)
        y2 = self.pool(y1)
        y3 = self.pool(y2)
        return self.cv2(torch.cat([y0, y1, y2, y3], 1))


def convs(model: nn.Module) -> list[tuple[str, Conv]]:
    """All layout-carrying convs of a network, in registration order."""
    return [(n, m) for n, m in model.named_modules() if isinstance(m, Conv)]
