"""A YOLOv8-style anchor-free student detector, written for halo.

Backbone of strided convs and C2f blocks, SPPF, a PAN neck (top-down then
bottom-up with concats) and a decoupled head per stride (8, 16, 32).  Box
regression is plain ltrb: four distances from the anchor point to the box
sides, softplus-activated and in units of the level's stride (no DFL: one
fixed 4-channel output per level keeps pruning and export simple).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from .classes import CLASSES
from .layers import C2f, SPPF, Conv, Widths, IMAGE
from .light import EMA, GSConv, VoVGSCSP

STRIDES = (8, 16, 32)


@dataclass(frozen=True)
class StudentConfig:
    """Multipliers follow the YOLOv8 scales (n: 0.25/0.33, s: 0.5/0.33)."""

    width: float = 0.25
    depth: float = 0.33
    imgsz: int = 320
    classes: tuple[str, ...] = field(default=CLASSES)
    max_channels: int = 1024
    # EMA after the backbone and GSConv / VoV-GSCSP in the neck (ablation).
    lightweight: bool = False

    @property
    def nc(self) -> int:
        return len(self.classes)

    def ch(self, c: int) -> int:
        # Widths are multiples of 8, which CPU kernels vectorise best.
        return max(8, math.ceil(min(c, self.max_channels) * self.width / 8) * 8)

    def n(self, d: int) -> int:
        return max(1, round(d * self.depth))


class Head(nn.Module):
    """Decoupled head: separate box and class branches for each level."""

    def __init__(self, ws: Widths, in_groups: tuple[str, ...], c_p3: int, nc: int) -> None:
        super().__init__()
        cb = max(16, c_p3 // 4)
        cc = max(c_p3, nc)
        self.box = nn.ModuleList()
        self.cls = nn.ModuleList()
        for i, g in enumerate(in_groups):
            self.box.append(
                nn.Sequential(
                    Conv(ws, (g,), f"head{i}.box0", cb, 3),
                    Conv(ws, (f"head{i}.box0",), f"head{i}.box1", cb, 3),
                    Conv(ws, (f"head{i}.box1",), "", 0, 1, bn=False, fixed_out=4),
                )
            )
            self.cls.append(
                nn.Sequential(
                    Conv(ws, (g,), f"head{i}.cls0", cc, 3),
                    Conv(ws, (f"head{i}.cls0",), f"head{i}.cls1", cc, 3),
                    Conv(ws, (f"head{i}.cls1",), "", 0, 1, bn=False, fixed_out=nc),
                )
            )

    def init_bias(self, imgsz: int) -> None:
        """Start class scores near a 1 % prior so early BCE is not swamped by
        the many negatives; boxes start at about one stride per side."""
        for seq in self.cls:
            last = seq[-1].conv
            if last.bias is not None:
                nn.init.constant_(last.bias, -math.log((1 - 0.01) / 0.01))
        for seq in self.box:
            last = seq[-1].conv
            if last.bias is not None:
                nn.init.constant_(last.bias, 0.5)
        del imgsz


class Student(nn.Module):
    """The detector. `forward` returns boxes (x1, y1, x2, y2 in input pixels,
    `[B, N, 4]`) and class logits (`[B, N, nc]`), anchors ordered stride 8, 16,
    32 and row-major within a level, as the daemon's yolov8 decoder expects."""

    def __init__(self, cfg: StudentConfig, widths: dict[str, int] | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        ws = Widths(widths)
        c = cfg.ch
        n = cfg.n
        c1, c2, c3, c4, c5 = c(64), c(128), c(256), c(512), c(1024)
        self.b0 = Conv(ws, (IMAGE,), "b0", c1, 3, 2)
        self.b1 = Conv(ws, ("b0",), "b1", c2, 3, 2)
        self.b2 = C2f(ws, "b2", ("b1",), c2, n(3), True)
        self.b3 = Conv(ws, (self.b2.out_group,), "b3", c3, 3, 2)
        self.b4 = C2f(ws, "b4", ("b3",), c3, n(6), True)
        self.b5 = Conv(ws, (self.b4.out_group,), "b5", c4, 3, 2)
        self.b6 = C2f(ws, "b6", ("b5",), c4, n(6), True)
        self.b7 = Conv(ws, (self.b6.out_group,), "b7", c5, 3, 2)
        self.b8 = C2f(ws, "b8", ("b7",), c5, n(3), True)
        self.b9 = SPPF(ws, "b9", (self.b8.out_group,), c5)
        p3, p4, p5 = self.b4.out_group, self.b6.out_group, self.b9.out_group
        self.ema = EMA(ws, p5) if cfg.lightweight else None
        if cfg.lightweight:
            self._light_neck(ws, p3, p4, p5)
        else:
            # Top-down path: upsample and concat with the finer backbone level.
            self.n1 = C2f(ws, "n1", (p5, p4), c4, n(3), False)
            self.n2 = C2f(ws, "n2", (self.n1.out_group, p3), c3, n(3), False)
            # Bottom-up path: strided conv and concat with the top-down outputs.
            self.n3 = Conv(ws, (self.n2.out_group,), "n3", c3, 3, 2)
            self.n4 = C2f(ws, "n4", ("n3", self.n1.out_group), c4, n(3), False)
            self.n5 = Conv(ws, (self.n4.out_group,), "n5", c4, 3, 2)
            self.n6 = C2f(ws, "n6", ("n5", p5), c5, n(3), False)
        outs = (self.n2.out_group, self.n4.out_group, self.n6.out_group)
        self.head = Head(ws, outs, ws.widths[outs[0]], cfg.nc)
        self.head.init_bias(cfg.imgsz)
        self.widths = dict(ws.widths)
        self.frozen = frozenset(ws.frozen)

    def _light_neck(self, ws: Widths, p3: str, p4: str, p5: str) -> None:
        """The same PAN wiring with VoV-GSCSP blocks and GSConv downsampling."""
        c, n = self.cfg.ch, self.cfg.n
        self.n1 = VoVGSCSP(ws, "n1", (p5, p4), c(512), n(3))
        self.n2 = VoVGSCSP(ws, "n2", (self.n1.out_group, p3), c(256), n(3))
        self.n3 = GSConv(ws, "n3", (self.n2.out_group,), c(256), 3, 2)
        self.n4 = VoVGSCSP(ws, "n4", (*self.n3.out_layout, self.n1.out_group), c(512), n(3))
        self.n5 = GSConv(ws, "n5", (self.n4.out_group,), c(512), 3, 2)
        self.n6 = VoVGSCSP(ws, "n6", (*self.n5.out_layout, p5), c(1024), n(3))

    def rebuild(self, widths: dict[str, int]) -> Student:
        """The same architecture with other group widths (used by pruning)."""
        return Student(self.cfg, widths)

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.b2(self.b1(self.b0(x)))
        p3 = self.b4(self.b3(x))
        p4 = self.b6(self.b5(p3))
        p5 = self.b9(self.b8(self.b7(p4)))
        if self.ema is not None:
            p5 = self.ema(p5)
        t4 = self.n1(torch.cat([F.interpolate(p5, scale_factor=2.0, mode="nearest"), p4], 1))
        o3 = self.n2(torch.cat([F.interpolate(t4, scale_factor=2.0, mode="nearest"), p3], 1))
        o4 = self.n4(torch.cat([self.n3(o3), t4], 1))
        o5 = self.n6(torch.cat([self.n5(o4), p5], 1))
        return [o3, o4, o5]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        boxes = []
        logits = []
        for i, feat in enumerate(self.features(x)):
            stride = STRIDES[i]
            b, _, h, w = feat.shape
            raw = self.head.box[i](feat)
            dist = F.softplus(raw) * stride
            ys = (torch.arange(h, dtype=x.dtype, device=x.device) + 0.5) * stride
            xs = (torch.arange(w, dtype=x.dtype, device=x.device) + 0.5) * stride
            ay = ys.view(1, h, 1).expand(1, h, w)
            ax = xs.view(1, 1, w).expand(1, h, w)
            x1 = ax - dist[:, 0]
            y1 = ay - dist[:, 1]
            x2 = ax + dist[:, 2]
            y2 = ay + dist[:, 3]
            boxes.append(torch.stack([x1, y1, x2, y2], -1).reshape(b, h * w, 4))
            cls = self.head.cls[i](feat)
            logits.append(cls.permute(0, 2, 3, 1).reshape(b, h * w, -1))
        return torch.cat(boxes, 1), torch.cat(logits, 1)


def anchors(imgsz: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Anchor points `[N, 2]` (x, y in pixels) and their strides `[N]`, in the
    order `Student.forward` emits them."""
    pts = []
    strides = []
    for s in STRIDES:
        g = imgsz // s
        ys, xs = torch.meshgrid(torch.arange(g), torch.arange(g), indexing="ij")
        p = torch.stack([xs, ys], -1).reshape(-1, 2).float() * s + s / 2
        pts.append(p)
        strides.append(torch.full((g * g,), float(s)))
    return torch.cat(pts), torch.cat(strides)


def num_anchors(imgsz: int) -> int:
    return sum((imgsz // s) ** 2 for s in STRIDES)
