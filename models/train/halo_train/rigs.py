"""Backgrounds from the Stellarium 360° landscapes: camera frames of random
rigs rendered by `halo sim-rig`, and horizon strips shaped like the daemon's
panorama tiles (90° of azimuth, the panorama's 35° of elevation, square
angular pixels)."""

from __future__ import annotations

import math
import random
import subprocess
from dataclasses import replace
from pathlib import Path

from PIL import Image

from .sources import STELLARIUM, Landscape

SKY = (170, 190, 215)
# The daemon's panorama (config/airframes/defaults.toml) and its detector tiles.
PANO_TOP_DEG = 15.0
PANO_BOTTOM_DEG = -20.0
TILE_DEG = 90.0


class RigError(Exception):
    """sim-rig failed or its recording held no frames."""


# Photos that end above this elevation get their ground continued down to it.
GROUND_TO_DEG = -60.0


def landscape_photo(ls: Landscape) -> tuple[Image.Image, Landscape]:
    """One equirectangular RGB image (sky filled) covering 360° × (top..bottom).

    Some landscapes end a little below the horizon (Stellarium draws a
    separate ground there); their lowest rows are mirrored downwards to
    GROUND_TO_DEG so rig cameras pitched down see ground, not black.  Returns
    the image and the landscape with its new bottom."""
    panels = [Image.open(STELLARIUM / ls.name / f).convert("RGBA") for f in ls.files]
    h = min(p.height for p in panels)
    panels = [p.resize((round(p.width * h / p.height), h), Image.BILINEAR) for p in panels]
    out = Image.new("RGBA", (sum(p.width for p in panels), h), SKY + (255,))
    x = 0
    for p in panels:
        out.alpha_composite(p, (x, 0))
        x += p.width
    rgb = out.convert("RGB")
    if ls.bottom_deg <= GROUND_TO_DEG:
        return rgb, ls
    rows_per_deg = rgb.height / (ls.top_deg - ls.bottom_deg)
    extra = round((ls.bottom_deg - GROUND_TO_DEG) * rows_per_deg)
    band = rgb.crop((0, max(0, rgb.height - extra), rgb.width, rgb.height)).transpose(Image.FLIP_TOP_BOTTOM)
    grown = Image.new("RGB", (rgb.width, rgb.height + extra))
    grown.paste(rgb, (0, 0))
    for y in range(rgb.height, rgb.height + extra, band.height):
        grown.paste(band, (0, y))
    return grown, replace(ls, bottom_deg=ls.bottom_deg - extra / rows_per_deg)


def horizon_strip(photo: Image.Image, ls: Landscape, azimuth_deg: float) -> Image.Image:
    """The panorama-tile view at `azimuth_deg` (left edge): rows from
    PANO_TOP_DEG to PANO_BOTTOM_DEG at the photo's horizontal resolution, sky
    where the photo ends."""
    px_per_deg_x = photo.width / 360.0
    px_per_deg_y = photo.height / (ls.top_deg - ls.bottom_deg)
    w = round(TILE_DEG * px_per_deg_x)
    h = round((PANO_TOP_DEG - PANO_BOTTOM_DEG) * px_per_deg_x)
    # Photo rows of the strip's top and bottom (may fall outside the photo).
    y_top = (ls.top_deg - PANO_TOP_DEG) * px_per_deg_y
    y_bot = (ls.top_deg - PANO_BOTTOM_DEG) * px_per_deg_y
    x0 = round(azimuth_deg * px_per_deg_x) % photo.width
    wrapped = Image.new("RGB", (photo.width + w, photo.height))
    wrapped.paste(photo, (0, 0))
    wrapped.paste(photo.crop((0, 0, w, photo.height)), (photo.width, 0))
    canvas = Image.new("RGB", (w, max(1, round(y_bot - y_top))), SKY)
    src_top, src_bot = max(0, round(y_top)), min(photo.height, round(y_bot))
    if src_bot > src_top:
        canvas.paste(wrapped.crop((x0, src_top, x0 + w, src_bot)), (0, src_top - round(y_top)))
    return canvas.resize((w, h), Image.BILINEAR)


def random_rig(rng: random.Random, defaults: Path, width: int = 640, height: int = 480) -> str:
    """An airframe TOML: 3–6 pinhole cameras round the ring, random field of
    view (always overlapping), pitch and roll; the replay source is never read."""
    n = rng.randint(3, 6)
    lines = [f'include = ["{defaults}"]', "", "[vehicle]", 'name = "dataset-rig"', "radius-m = 0.35", ""]
    # Never opened: sim-rig only renders the cameras.
    lines += ["[link]", 'address = "udpout:127.0.0.1:14540"', ""]
    for i in range(n):
        hfov = rng.uniform(max(65.0, 360.0 / n + 12.0), 115.0)
        fx = (width / 2) / math.tan(math.radians(hfov / 2))
        yaw = (i * 360.0 / n + rng.uniform(-4.0, 4.0)) % 360.0
        lines += [
            "[[camera]]",
            f'name = "cam{i}"',
            'source = "replay:unused.mcap"',
            f"width = {width}",
            f"height = {height}",
            "fps = 10",
            'pixel-format = "rgb24"',
            "[camera.intrinsics]",
            'model = "pinhole"',
            f"fx = {fx:.3f}",
            f"fy = {fx:.3f}",
            f"cx = {width / 2:.1f}",
            f"cy = {height / 2:.1f}",
            "distortion = [0.0, 0.0, 0.0, 0.0, 0.0]",
            "[camera.extrinsics]",
            f"yaw-deg = {yaw:.2f}",
            f"pitch-deg = {rng.uniform(-20.0, 5.0):.2f}",
            f"roll-deg = {rng.uniform(-5.0, 5.0):.2f}",
            "position-m = [0.0, 0.0, 0.0]",
            "",
        ]
    return "\n".join(lines)


def render_rig(halo: Path, airframe: Path, photo: Path, ls: Landscape, out: Path, seed: int) -> list[bytes]:
    """One frame set of the rig; returns its JPEG frames in camera order."""
    cmd = [
        str(halo),
        "sim-rig",
        "--airframe",
        str(airframe),
        "--panorama",
        str(photo),
        "--projection",
        "equirect",
        f"--top-deg={ls.top_deg}",
        f"--bottom-deg={ls.bottom_deg}",
        "--frames",
        "1",
        "--seed",
        str(seed),
        "--jpeg-quality",
        "90",
        "--out",
        str(out),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RigError(f"{' '.join(cmd)} exited {res.returncode}: {res.stderr.strip()[-400:]}")
    frames = jpegs_in(out)
    if not frames:
        raise RigError(f"{out}: no camera frames")
    return frames


def jpegs_in(recording: Path) -> list[bytes]:
    """The JPEG payloads of a halo recording's camera topics, in log order.

    A frame message is a foxglove.CompressedImage whose `data` field holds
    one JPEG; the bytes from its start-of-image marker to the last
    end-of-image marker are it (the fields after `data` are not JPEG)."""
    from mcap.reader import make_reader

    out = []
    with open(recording, "rb") as f:
        reader = make_reader(f)
        for schema, _channel, message in reader.iter_messages():
            if schema is None or schema.name != "foxglove.CompressedImage":
                continue
            data = message.data
            start = data.find(b"\xff\xd8\xff")
            end = data.rfind(b"\xff\xd9")
            if start >= 0 and end > start:
                out.append(bytes(data[start : end + 2]))
    return out
