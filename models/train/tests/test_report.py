import warnings

import torch
from torch import nn

from halo_train.report import bench_airframe, eval_airframe, markdown, onnx_capacity


def test_onnx_capacity_counts_conv_macs_and_weights(tmp_path):
    net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.ReLU(), nn.Conv2d(8, 4, 1, stride=2, bias=False)).eval()
    path = tmp_path / "net.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net, torch.zeros(1, 3, 16, 16), str(path), dynamo=False, opset_version=17)
    cap = onnx_capacity(path)
    # 2 FLOPs per MAC: 3x3x3x8 weights at 16x16, then 8x4 at 8x8.
    assert cap["gflops"] * 1e9 == 2 * (216 * 256 + 32 * 64)
    assert round(cap["params_m"] * 1e6) == 216 + 8 + 32


def test_airframes_name_the_model(tmp_path):
    model = tmp_path / "m.onnx"
    text = eval_airframe(model, teacher=False, imgsz=320)
    assert 'format = "yolov8"' in text and "input-size = [320, 320]" in text and str(model) in text
    assert 'format = "yolov8"' not in eval_airframe(model, teacher=True, imgsz=512)
    assert "detector-student.toml" in bench_airframe(model, teacher=False)
    assert "detector-centernet.toml" in bench_airframe(model, teacher=True)


def test_markdown_row():
    row = {
        "variant": "p50",
        "params_m": 1.234,
        "gflops": 0.5,
        "test-exact": {"map50": 0.5, "map50_95": 0.25},
        "ort_ms_1t": 10.04,
        "ort_ms_2t": 6.0,
        "bench": {"fps": 12.345, "stage_p50_ms": {"detect": 60.2}},
    }
    out = markdown([row])
    assert "| p50 | 1.23 | 0.50 | 0.500 / 0.250 | — | — | 10.0 | 6.0 | 12.35 (60) |" in out
