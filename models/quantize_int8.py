"""INT8 static quantisation of the re-shaped CenterNet, calibrated on real frames.

`onnxruntime.quantization.quantize_static`: QDQ format, per-channel signed
weights, unsigned activations, MinMax ranges (the heat-map peaks decide
detections, so ranges are not clipped).  Weights use 7 bits
(`reduce_range`): AVX2 without VNNI multiplies u8·s8 pairs with `vpmaddubsw`,
whose 16-bit sums saturate at full 8-bit range — measured here, full range
broke the head features (correlation 0.48 with float against 0.86).  The peak decode (`halo_decode/`)
stays float.  The calibration frames are real images from Debian packages,
never from the hand-checked test set (`models/train/checked/`):

- horizon strips of the Stellarium landscapes that no test uses (every
  45°, shaped as the daemon's panorama tiles: square angular pixels, letterbox
  grey above and below);
- the opencv-doc photos with people and vehicles (the test set uses none of
  them), letterboxed into the same input and into the teacher's 512².

Only packages that `scripts/setup` installs (stellarium-data, opencv-doc), so
every setup calibrates on the same frames and builds the same model.

    python quantize_int8.py FP32.onnx INT8.onnx [--height 224 --width 576]
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
import onnx
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent / "train"))
from halo_train.rigs import horizon_strip, landscape_photo  # noqa: E402  (PIL only, no torch)
from halo_train.progress import Progress  # noqa: E402  (a bar on a terminal only)
from halo_train.sources import LANDSCAPES, OPENCV  # noqa: E402

PAD = 114
FLOAT_NODES = (
    "halo_decode/",
    "tower_0/CenternetHead/centernet_cls_output/BiasAdd",
    "tower_0/CenternetHead/centernet_wh_output/BiasAdd",
    "tower_0/Sigmoid",
    "tower_0/mul",
)
# Photos for calibration: none of them is in the hand-checked test set.
CALIB_PHOTOS = [
    OPENCV / n
    for n in (
        "messi5.jpg",
        "basketball1.png",
        "basketball2.png",
        "home.jpg",
        "building.jpg",
        "aero1.jpg",
        "aero3.jpg",
        "leuvenA.jpg",
        "licenseplate_motion.jpg",
        "stuff.jpg",
    )
]


def letterbox(img: Image.Image, w: int, h: int) -> np.ndarray:
    """`img` scaled to fit w×h, centred on grey 114; float32 NHWC 0..1."""
    s = min(w / img.width, h / img.height)
    cw, ch = max(1, round(img.width * s)), max(1, round(img.height * s))
    canvas = Image.new("RGB", (w, h), (PAD, PAD, PAD))
    canvas.paste(img.convert("RGB").resize((cw, ch), Image.BILINEAR), ((w - cw) // 2, (h - ch) // 2))
    return np.asarray(canvas, np.float32)[None] / 255.0


def calibration_inputs(h: int, w: int) -> list[np.ndarray]:
    out = []
    for ls in LANDSCAPES:
        if ls.split != "train":
            continue
        photo, grown = landscape_photo(ls)
        out += [letterbox(horizon_strip(photo, grown, az), w, h) for az in range(0, 360, 45)]
    missing = [str(p) for p in CALIB_PHOTOS if not p.exists()]
    if missing:
        raise FileNotFoundError(f"calibration photos missing (apt-get install opencv-doc): {missing}")
    photos = [Image.open(p) for p in CALIB_PHOTOS]
    # Photos also at the teacher's square input: objects at the sizes the
    # heat-map peaks of a full-resolution tile reach (the ranges are per tensor,
    # reduced per run, so the shapes may differ).
    out += [letterbox(p, w, h) for p in photos] + [letterbox(p, 512, 512) for p in photos]
    return out


def quantize(src: Path, dst: Path, h: int, w: int, reduce_range: bool = True, quiet: bool = False) -> int:
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    inputs = calibration_inputs(h, w)
    name = onnx.load(str(src)).graph.input[0].name

    bar = Progress("calibrating", len(inputs), quiet=quiet)

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.it = iter(inputs)
            self.ended = False

        def get_next(self):
            x = next(self.it, None)
            if x is None:
                if not self.ended:
                    self.ended = True
                    bar.finish()
                return None
            bar.advance()
            return {name: x}

    model = onnx.load(str(src))
    # The decode and the two output convs with their activations stay float:
    # the class logits' range decides every score, and a calibration set
    # without large objects would clip it.
    decode = [n.name for n in model.graph.node if n.name.startswith(FLOAT_NODES)]
    quantize_static(
        str(src),
        str(dst),
        Reader(),
        quant_format=QuantFormat.QDQ,
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        reduce_range=reduce_range,
        calibrate_method=CalibrationMethod.MinMax,
        nodes_to_exclude=decode,
        extra_options={"ActivationSymmetric": False, "WeightSymmetric": True},
    )
    return len(inputs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    ap.add_argument("--height", type=int, default=224)
    ap.add_argument("--width", type=int, default=576)
    ap.add_argument("--full-range", action="store_true", help="8-bit weights (VNNI / ARM dot-product CPUs)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar (none is drawn off a terminal anyway)")
    a = ap.parse_args()
    # onnxruntime.quantization warns on the root logger once per excluded or
    # unsupported node (hundreds of lines); errors still show.
    logging.basicConfig(level=logging.ERROR)
    n = quantize(a.src, a.dst, a.height, a.width, reduce_range=not a.full_range, quiet=a.quiet)
    print(f"calibrated on {n} real frames at {a.width}x{a.height}: {a.dst}")


if __name__ == "__main__":
    main()
