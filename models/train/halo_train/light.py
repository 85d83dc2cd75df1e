"""The optional lightweight modules: EMA attention after the backbone, GSConv
and VoV-GSCSP in the neck (``StudentConfig(lightweight=True)``).

Written here from the modules' published descriptions.  Their channel
structure does not fit per-channel pruning (EMA shares weights across channel
groups, GSConv's depthwise half and shuffle tie channels together, the
GS-bottleneck adds a shuffled concat to a shortcut), so their groups are
marked frozen: pruning keeps them whole and still prunes everything around
them, including the convs that feed them.
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import Conv, Widths


class EMA(nn.Module):
    """Efficient multi-scale attention: channels split into `factor` groups;
    per group a 1x1 branch gated by pooled height/width context and a 3x3
    branch, mixed by cross-spatial attention (softmax over channels of each
    branch's pooled descriptor applied to the other branch's map)."""

    copy_whole = True

    def __init__(self, ws: Widths, group: str, factor: int = 8) -> None:
        super().__init__()
        c = ws.widths[group]
        if c % factor:
            raise ValueError(f"EMA on {c} channels: not divisible by {factor}")
        ws.frozen.add(group)
        self.g = factor
        cg = c // factor
        self.conv1 = nn.Conv2d(cg, cg, 1)
        self.conv3 = nn.Conv2d(cg, cg, 3, padding=1)
        self.norm = nn.GroupNorm(cg, cg)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        gx = x.reshape(-1, c // self.g, h, w)
        xh = gx.mean(3, keepdim=True)
        xw = gx.mean(2, keepdim=True).permute(0, 1, 3, 2)
        hw = self.conv1(torch.cat([xh, xw], 2))
        ah, aw = torch.split(hw, [h, w], 2)
        x1 = self.norm(gx * ah.sigmoid() * aw.permute(0, 1, 3, 2).sigmoid())
        x2 = self.conv3(gx)
        n = gx.shape[0]
        d1 = torch.softmax(x1.mean((2, 3)), -1).reshape(n, 1, -1)
        d2 = torch.softmax(x2.mean((2, 3)), -1).reshape(n, 1, -1)
        m1 = x1.reshape(n, c // self.g, h * w)
        m2 = x2.reshape(n, c // self.g, h * w)
        weights = (d1 @ m2 + d2 @ m1).reshape(n, 1, h, w)
        return (gx * weights.sigmoid()).reshape(b, c, h, w)


class GSConv(nn.Module):
    """Dense conv to half the output, a 5x5 depthwise conv of that half, the
    two concatenated and channel-shuffled (halves interleaved)."""

    def __init__(
        self, ws: Widths, name: str, in_layout: tuple[str, ...], c_out: int, k: int = 1, s: int = 1, act: bool = True
    ) -> None:
        super().__init__()
        g = f"{name}.x1"
        self.cv1 = Conv(ws, in_layout, g, c_out // 2, k, s, act=act)
        self.cv2 = Conv(ws, (g,), g, c_out // 2, 5, 1, act=act, depthwise=True)
        ws.frozen.add(g)
        self.out_layout = (g, g)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.cv1(x)
        y = torch.cat([a, self.cv2(a)], 1)
        b, c, h, w = y.shape
        return y.reshape(b, 2, c // 2, h, w).transpose(1, 2).reshape(b, c, h, w)


class GSBottleneck(nn.Module):
    """Two GSConvs plus a 1x1 shortcut conv, added."""

    def __init__(self, ws: Widths, name: str, in_group: str, c: int) -> None:
        super().__init__()
        self.gs1 = GSConv(ws, f"{name}.gs1", (in_group,), c // 2, 1)
        self.gs2 = GSConv(ws, f"{name}.gs2", self.gs1.out_layout, c, 3, act=False)
        self.out_group = f"{name}.sc"
        self.sc = Conv(ws, (in_group,), self.out_group, c, 1, act=False)
        ws.frozen.add(self.out_group)
        if ws.of(self.gs2.out_layout) != ws.widths[self.out_group]:
            raise ValueError(f"{name}: GSConv and shortcut widths differ")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.gs2(self.gs1(x)) + self.sc(x)


class VoVGSCSP(nn.Module):
    """One-shot aggregation CSP: a GS-bottleneck chain on one 1x1 branch,
    concatenated with a second 1x1 branch and fused by a 1x1 conv."""

    def __init__(self, ws: Widths, name: str, in_layout: tuple[str, ...], c_out: int, n: int) -> None:
        super().__init__()
        c_half = max(8, c_out // 2)
        self.cv1 = Conv(ws, in_layout, f"{name}.cv1", c_half)
        group = f"{name}.cv1"
        blocks = []
        for i in range(n):
            block = GSBottleneck(ws, f"{name}.m{i}", group, c_half)
            blocks.append(block)
            group = block.out_group
        self.m = nn.Sequential(*blocks)
        self.cv2 = Conv(ws, in_layout, f"{name}.cv2", c_half)
        self.cv3 = Conv(ws, (group, f"{name}.cv2"), f"{name}.cv3", c_out)
        self.out_group = f"{name}.cv3"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cv3(torch.cat([self.m(self.cv1(x)), self.cv2(x)], 1))
