"""YOLO-txt dataset: `images/*.jpg|png` beside `labels/*.txt`, one line per box,
`class cx cy w h` normalised to the image size (the dataset builder's format).

Images are letterboxed to a square input (RGB, 0..1), the daemon's tile shape.
Augmentation (training only): random scale 0.6–1.4 and placement, horizontal
flip, brightness/contrast jitter.  Targets come out as `[M, 5]` rows
(class, x1, y1, x2, y2) in input pixels.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch
from PIL import Image

IMAGE_EXTS = (".jpg", ".jpeg", ".png")
FILL = 114 / 255
MIN_BOX_PX = 2.0


class DatasetError(Exception):
    """A dataset folder or label file is malformed."""


def read_labels(path: Path, nc: int) -> np.ndarray:
    """`[M, 5]` float rows (class, cx, cy, w, h normalised); empty if no file."""
    if not path.exists():
        return np.zeros((0, 5), dtype=np.float32)
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 5:
            raise DatasetError(f"{path}:{lineno}: want 5 fields, got {len(parts)}")
        try:
            vals = [float(p) for p in parts]
        except ValueError as err:
            raise DatasetError(f"{path}:{lineno}: {err}") from err
        cls = int(vals[0])
        if cls != vals[0] or not 0 <= cls < nc:
            raise DatasetError(f"{path}:{lineno}: class {parts[0]} not in 0..{nc - 1}")
        if not all(0.0 <= v <= 1.0 for v in vals[1:]):
            raise DatasetError(f"{path}:{lineno}: box not normalised")
        rows.append(vals)
    return np.array(rows, dtype=np.float32).reshape(-1, 5)


class YoloDataset(torch.utils.data.Dataset):
    def __init__(self, root: Path, imgsz: int, nc: int, augment: bool, seed: int = 0) -> None:
        self.root = Path(root)
        self.imgsz = imgsz
        self.nc = nc
        self.augment = augment
        self.seed = seed
        # Set by the training loop; augmentation is seeded by (seed, epoch,
        # index) so a resumed run sees exactly the images it would have seen.
        self.epoch = 0
        img_dir = self.root / "images"
        if not img_dir.is_dir():
            raise DatasetError(f"{img_dir} is not a folder")
        self.images = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_EXTS)
        if not self.images:
            raise DatasetError(f"no images in {img_dir}")
        # Labels are read once: they are small and validation errors surface early.
        self.labels = [read_labels(self.root / "labels" / f"{p.stem}.txt", nc) for p in self.images]

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        with Image.open(self.images[i]) as im:
            img = im.convert("RGB")
        w0, h0 = img.size
        lab = self.labels[i]
        rng = random.Random((self.seed * 1_000_003 + self.epoch) * 1_000_003 + i)
        s = self.imgsz
        scale = s / max(w0, h0)
        if self.augment:
            scale *= rng.uniform(0.6, 1.4)
        nw, nh = max(1, round(w0 * scale)), max(1, round(h0 * scale))
        img = img.resize((nw, nh), Image.BILINEAR)
        if self.augment:
            dx = rng.randint(min(0, s - nw), max(0, s - nw))
            dy = rng.randint(min(0, s - nh), max(0, s - nh))
        else:
            dx, dy = (s - nw) // 2, (s - nh) // 2
        canvas = np.full((s, s, 3), FILL, dtype=np.float32)
        arr = np.asarray(img, dtype=np.float32) / 255.0
        x0, y0 = max(0, dx), max(0, dy)
        x1, y1 = min(s, dx + nw), min(s, dy + nh)
        canvas[y0:y1, x0:x1] = arr[y0 - dy : y1 - dy, x0 - dx : x1 - dx]
        boxes = np.zeros((len(lab), 5), dtype=np.float32)
        boxes[:, 0] = lab[:, 0]
        boxes[:, 1] = (lab[:, 1] - lab[:, 3] / 2) * nw + dx
        boxes[:, 2] = (lab[:, 2] - lab[:, 4] / 2) * nh + dy
        boxes[:, 3] = (lab[:, 1] + lab[:, 3] / 2) * nw + dx
        boxes[:, 4] = (lab[:, 2] + lab[:, 4] / 2) * nh + dy
        if self.augment:
            if rng.random() < 0.5:
                canvas = canvas[:, ::-1]
                boxes[:, [1, 3]] = s - boxes[:, [3, 1]]
            gain = rng.uniform(0.7, 1.3)
            bias = rng.uniform(-0.1, 0.1)
            canvas = np.clip(canvas * gain + bias, 0.0, 1.0)
        boxes[:, 1:] = boxes[:, 1:].clip(0, s)
        ok = ((boxes[:, 3] - boxes[:, 1]) >= MIN_BOX_PX) & ((boxes[:, 4] - boxes[:, 2]) >= MIN_BOX_PX)
        chw = torch.from_numpy(np.ascontiguousarray(canvas.transpose(2, 0, 1)))
        return chw, torch.from_numpy(boxes[ok])


def collate(batch: list[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, list[torch.Tensor]]:
    return torch.stack([b[0] for b in batch]), [b[1] for b in batch]
