"""ONNX export in the daemon's `yolov8` format.

Output `[B, 4 + nc, N]`: rows cx, cy, w, h in input pixels, then one sigmoid
score per class (no objectness); N anchors ordered stride 8, 16, 32.  Input
`[B, 3, S, S]` float RGB in 0..1.  The batch axis is dynamic.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch import nn

from .student import Student, num_anchors


class YoloV8Output(nn.Module):
    """Wraps a student so its output is the daemon's tensor layout."""

    def __init__(self, model: Student) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        boxes, logits = self.model(x)
        xy = (boxes[..., :2] + boxes[..., 2:]) * 0.5
        wh = boxes[..., 2:] - boxes[..., :2]
        out = torch.cat([xy, wh, torch.sigmoid(logits)], -1)
        return out.permute(0, 2, 1)


class ExportError(Exception):
    """The exporter failed or produced a graph that does not check."""


def export_onnx(model: Student, path: Path, imgsz: int | None = None, opset: int = 17) -> Path:
    """Write `model` to `path` as ONNX (opset >= 13) and check the graph."""
    if opset < 13:
        raise ExportError(f"opset {opset} < 13")
    size = imgsz or model.cfg.imgsz
    wrapped = YoloV8Output(model).eval()
    dummy = torch.zeros(1, 3, size, size)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with warnings.catch_warnings():
            # The TorchScript exporter (deprecated upstream, still shipped):
            # deterministic, no extra dependency, and dynamic_axes gives
            # exactly one symbolic (batch) dimension.
            warnings.simplefilter("ignore", DeprecationWarning)
            # GroupNorm (EMA) checks the traced batch size in Python; the
            # tests run the export at batch 2 against torch to cover it.
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            torch.onnx.export(
                wrapped,
                (dummy,),
                str(path),
                input_names=["images"],
                output_names=["output0"],
                dynamic_axes={"images": {0: "batch"}, "output0": {0: "batch"}},
                opset_version=opset,
                dynamo=False,
            )
    except Exception as err:  # the exporter raises many unrelated types
        raise ExportError(f"torch.onnx.export failed: {err}") from err
    import onnx

    graph = onnx.load(str(path))
    # The exporter leaves the non-batch output dims symbolic; the daemon reads
    # nc and N from the declared shape, so state them.
    dims = graph.graph.output[0].type.tensor_type.shape.dim
    if len(dims) != 3:
        raise ExportError(f"output has rank {len(dims)}, want 3")
    dims[1].dim_value = 4 + model.cfg.nc
    dims[2].dim_value = num_anchors(size)
    try:
        onnx.checker.check_model(graph, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as err:
        raise ExportError(f"exported graph does not check: {err}") from err
    onnx.save(graph, str(path))
    return path
