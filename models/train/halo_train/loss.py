"""Detection loss with a centre-based assignment (FCOS-like, documented
rather than task-aligned: simple, deterministic and cheap on CPU).

Assignment, per image: an anchor point is positive for a ground-truth box when
it lies inside the box, within 2.5 strides of the box centre, and the box's
largest anchor-to-side distance falls in the anchor level's size range (small
boxes on stride 8, large on stride 32).  An anchor claimed by several boxes
takes the smallest.  A box that claims no anchor (tiny boxes) takes the
stride-8 anchor nearest its centre.  Loss: BCE on all class logits (target 1
for the positive's class, 0 elsewhere) summed and divided by the number of
positives, plus 1 − CIoU on positive boxes, weighted by BOX_WEIGHT.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

CENTRE_RADIUS = 2.5
BOX_WEIGHT = 5.0
# Largest anchor-to-side distance (pixels) each stride handles; sized for a
# 320-pixel input and scaled with the input size.
RANGES_AT_320 = {8: (0.0, 40.0), 16: (40.0, 80.0), 32: (80.0, math.inf)}


def ciou(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Complete IoU of matching rows of two `[n, 4]` xyxy box sets."""
    iw = (torch.min(a[:, 2], b[:, 2]) - torch.max(a[:, 0], b[:, 0])).clamp(min=0)
    ih = (torch.min(a[:, 3], b[:, 3]) - torch.max(a[:, 1], b[:, 1])).clamp(min=0)
    inter = iw * ih
    wa, ha = a[:, 2] - a[:, 0], a[:, 3] - a[:, 1]
    wb, hb = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    union = wa * ha + wb * hb - inter + eps
    iou = inter / union
    cw = torch.max(a[:, 2], b[:, 2]) - torch.min(a[:, 0], b[:, 0])
    ch = torch.max(a[:, 3], b[:, 3]) - torch.min(a[:, 1], b[:, 1])
    diag = cw**2 + ch**2 + eps
    dist = ((a[:, 0] + a[:, 2] - b[:, 0] - b[:, 2]) ** 2 + (a[:, 1] + a[:, 3] - b[:, 1] - b[:, 3]) ** 2) / 4
    v = (4 / math.pi**2) * (torch.atan(wb / (hb + eps)) - torch.atan(wa / (ha + eps))) ** 2
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - dist / diag - alpha * v


def assign(
    points: torch.Tensor, strides: torch.Tensor, gt: torch.Tensor, imgsz: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Positive mask `[N]` and assigned box index `[N]` for boxes `gt [M, 4]`."""
    n = points.shape[0]
    m = gt.shape[0]
    dev = points.device
    if m == 0:
        return torch.zeros(n, dtype=torch.bool, device=dev), torch.zeros(n, dtype=torch.long, device=dev)
    px, py = points[:, 0:1], points[:, 1:2]
    ltrb = torch.stack([px - gt[:, 0], py - gt[:, 1], gt[:, 2] - px, gt[:, 3] - py], -1)
    inside = ltrb.amin(-1) > 0
    cx = (gt[:, 0] + gt[:, 2]) / 2
    cy = (gt[:, 1] + gt[:, 3]) / 2
    r = CENTRE_RADIUS * strides[:, None]
    centre = ((px - cx).abs() < r) & ((py - cy).abs() < r)
    scale = imgsz / 320.0
    lo = torch.zeros(n, device=dev)
    hi = torch.zeros(n, device=dev)
    for s, (a, b) in RANGES_AT_320.items():
        sel = strides == s
        lo[sel] = a * scale
        hi[sel] = b * scale
    maxd = ltrb.amax(-1)
    in_range = (maxd >= lo[:, None]) & (maxd <= hi[:, None])
    cand = inside & centre & in_range
    area = (gt[:, 2] - gt[:, 0]) * (gt[:, 3] - gt[:, 1])
    cost = torch.where(cand, area[None, :].expand(n, m), torch.full((n, m), math.inf, device=dev))
    idx = cost.argmin(1)
    fg = cand.any(1)
    orphans = (~cand.any(0)).nonzero().flatten()
    if orphans.numel():
        fine = (strides == strides.min()).nonzero().flatten()
        for j in orphans.tolist():
            d = (points[fine, 0] - cx[j]) ** 2 + (points[fine, 1] - cy[j]) ** 2
            k = fine[d.argmin()]
            fg[k] = True
            idx[k] = j
    return fg, idx


def detection_loss(
    boxes: torch.Tensor,
    logits: torch.Tensor,
    targets: list[torch.Tensor],
    points: torch.Tensor,
    strides: torch.Tensor,
    imgsz: int,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Loss for a batch: `boxes [B, N, 4]` xyxy pixels, `logits [B, N, nc]`,
    `targets[b] [M, 5]` rows (class, x1, y1, x2, y2) in pixels."""
    cls_t = torch.zeros_like(logits)
    box_terms = []
    n_pos = 0
    for b, t in enumerate(targets):
        fg, idx = assign(points, strides, t[:, 1:5], imgsz)
        if not fg.any():
            continue
        gi = idx[fg]
        cls_t[b, fg, t[gi, 0].long()] = 1.0
        box_terms.append(1.0 - ciou(boxes[b, fg], t[gi, 1:5]))
        n_pos += int(fg.sum())
    norm = max(1, n_pos)
    cls_loss = F.binary_cross_entropy_with_logits(logits, cls_t, reduction="sum") / norm
    if box_terms:
        box_loss = torch.cat(box_terms).sum() / norm
    else:
        box_loss = boxes.sum() * 0.0
    total = cls_loss + BOX_WEIGHT * box_loss
    return total, {"cls": float(cls_loss.detach()), "box": float(box_loss.detach()), "pos": float(n_pos)}
