"""A tiny synthetic YOLO-txt set (coloured rectangles on noise) for tests and
smoke runs only: it exercises the loader and the loop, it is not training data."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def make_synthetic(root: Path, n: int, size: int, nc: int, seed: int = 0) -> Path:
    rng = random.Random(seed)
    nrng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "labels").mkdir(parents=True, exist_ok=True)
    for i in range(n):
        noise = nrng.integers(0, 80, size=(size, size, 3), dtype=np.uint8)
        img = Image.fromarray(noise)
        draw = ImageDraw.Draw(img)
        lines = []
        for _ in range(rng.randint(1, 3)):
            cls = rng.randrange(nc)
            w = rng.uniform(0.1, 0.4) * size
            h = rng.uniform(0.1, 0.4) * size
            x = rng.uniform(0, size - w)
            y = rng.uniform(0, size - h)
            colour = ((cls * 70) % 255 + 60, (cls * 130) % 255, 200 - cls * 20)
            draw.rectangle([x, y, x + w, y + h], fill=colour)
            lines.append(f"{cls} {(x + w / 2) / size:.6f} {(y + h / 2) / size:.6f} {w / size:.6f} {h / size:.6f}")
        img.save(root / "images" / f"{i:04d}.jpg", quality=90)
        (root / "labels" / f"{i:04d}.txt").write_text("\n".join(lines) + "\n")
    return root
