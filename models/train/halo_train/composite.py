"""Exact-label composites: real object cut-outs pasted into real backgrounds.

A cut-out is the teacher's box on a real photo (background included, as the
daemon's sim-rig billboards are); it is pasted at a chosen size and place, so
its label is known exactly: the pasted rectangle, clipped to the image.  The
edge is feathered over a few pixels so the paste has no hard seam for the
student to learn instead of the object.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
from PIL import Image

FEATHER_PX = 3
# A pasted object is at least this tall, and keeps this much of its area inside the image.
MIN_HEIGHT_PX = 10
MIN_VISIBLE = 0.6
MAX_OVERLAP_IOU = 0.05


@dataclass(frozen=True)
class Cutout:
    """One object crop: RGB pixels and its class id."""

    cls: int
    pixels: Image.Image
    source: str


@dataclass(frozen=True)
class Placed:
    """A pasted object, in pixels of the composite: class, x1, y1, x2, y2."""

    cls: int
    box: tuple[float, float, float, float]


def crop_cutout(photo: Image.Image, box: tuple[float, float, float, float], cls: int, source: str) -> Cutout:
    x1, y1, x2, y2 = (round(v) for v in box)
    x1, y1 = max(0, x1), max(0, y1)
    x2, y2 = min(photo.width, x2), min(photo.height, y2)
    if x2 - x1 < 2 or y2 - y1 < 2:
        raise ValueError(f"{source}: box {box} is empty inside {photo.size}")
    return Cutout(cls, photo.convert("RGB").crop((x1, y1, x2, y2)), source)


def feather_mask(w: int, h: int, px: int = FEATHER_PX) -> Image.Image:
    """Alpha 255 inside, ramping to 0 over `px` pixels at every edge."""
    xs = np.minimum(np.arange(w) + 1, w - np.arange(w)).astype(np.float32)
    ys = np.minimum(np.arange(h) + 1, h - np.arange(h)).astype(np.float32)
    d = np.minimum(xs[None, :], ys[:, None])
    a = np.clip(d / max(1, px), 0.0, 1.0) * 255.0
    return Image.fromarray(a.astype(np.uint8), "L")


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def paste(background: Image.Image, cut: Cutout, x: int, y: int, height: int) -> tuple[Image.Image, Placed | None]:
    """Paste `cut` scaled to `height` pixels with its top-left at (x, y).

    Returns the new image and the exact label, or None when too little of
    the object stays inside the image to count as a box."""
    scale = height / cut.pixels.height
    w = max(2, round(cut.pixels.width * scale))
    h = max(2, height)
    obj = cut.pixels.resize((w, h), Image.BILINEAR)
    out = background.convert("RGB").copy()
    out.paste(obj, (x, y), feather_mask(w, h))
    x1, y1 = max(0, x), max(0, y)
    x2, y2 = min(out.width, x + w), min(out.height, y + h)
    if x2 <= x1 or y2 <= y1 or (x2 - x1) * (y2 - y1) < MIN_VISIBLE * w * h:
        return out, None
    return out, Placed(cut.cls, (float(x1), float(y1), float(x2), float(y2)))


def compose(
    background: Image.Image,
    cutouts: list[Cutout],
    rng: random.Random,
    count: int,
    max_height_share: float = 0.6,
) -> tuple[Image.Image, list[Placed]]:
    """Paste `count` random cut-outs at random log-uniform sizes and places,
    never overlapping each other by more than MAX_OVERLAP_IOU."""
    img = background.convert("RGB")
    placed: list[Placed] = []
    lo = np.log(MIN_HEIGHT_PX)
    hi = np.log(max(MIN_HEIGHT_PX + 1, max_height_share * img.height))
    for _ in range(count):
        for _attempt in range(20):
            cut = cutouts[rng.randrange(len(cutouts))]
            h = round(float(np.exp(rng.uniform(lo, hi))))
            w = max(2, round(cut.pixels.width * h / cut.pixels.height))
            if w > img.width:
                continue
            # Objects may be cut by the frame edge (up to 1 − MIN_VISIBLE of them).
            x = rng.randint(-w // 4, img.width - 3 * w // 4)
            y = rng.randint(-h // 4, img.height - 3 * h // 4)
            cand = (x, y, x + w, y + h)
            if any(_iou(cand, p.box) > MAX_OVERLAP_IOU for p in placed):
                continue
            img, label = paste(img, cut, x, y, h)
            if label is not None:
                placed.append(label)
            break
    return img, placed


def yolo_lines(placed: list[Placed], width: int, height: int) -> list[str]:
    """YOLO txt rows (class cx cy w h, normalised) for pixel boxes."""
    rows = []
    for p in placed:
        x1, y1, x2, y2 = p.box
        rows.append(
            f"{p.cls} {(x1 + x2) / 2 / width:.6f} {(y1 + y2) / 2 / height:.6f} "
            f"{(x2 - x1) / width:.6f} {(y2 - y1) / height:.6f}"
        )
    return rows
