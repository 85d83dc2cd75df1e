"""ONNX export → `halo detect` round trip: the daemon, given an exported
student, finds the same boxes as a numpy decode of onnxruntime's output."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from PIL import Image

from halo_train.classes import CLASSES
from halo_train.export import export_onnx
from halo_train.metrics import box_iou, nms
from halo_train.report import eval_airframe
from halo_train.student import Student, StudentConfig

REPO = Path(__file__).resolve().parents[3]
SIZE = 320


def halo_binary() -> Path:
    env = os.environ.get("HALO_BIN")
    path = Path(env) if env else REPO / "target" / "debug" / "halo"
    if not path.exists():
        pytest.skip(f"{path} not built (scripts/test runs cargo test first)")
    return path


def halo_detect(halo: Path, airframe: Path, image: Path) -> dict:
    cmd = [str(halo), "detect", "--airframe", str(airframe), "--image", str(image), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def reference(model: Path, image: np.ndarray, threshold: float) -> list[tuple[int, float, np.ndarray]]:
    """A 320×320 image needs no letterbox: the input is the pixels / 255."""
    sess = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    x = (image.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
    y = sess.run(None, {sess.get_inputs()[0].name: x})[0][0]
    cxcywh, scores = y[:4].T, y[4:].T
    cls = scores.argmax(1)
    best = scores.max(1)
    keep = best >= threshold
    xyxy = np.concatenate([cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], 1)[keep]
    b, s, c = torch.from_numpy(xyxy), torch.from_numpy(best[keep]), torch.from_numpy(cls[keep])
    idx = nms(b + c[:, None].float() * 4096.0, s, 0.5)[:100]
    return [(int(c[i]), float(s[i]), xyxy[i]) for i in idx.tolist()]


SHIPPED = REPO / "models" / "student" / "halo-student.onnx"
FRAME = REPO / "tests" / "fixtures" / "detect" / "vtest-frame0.jpg"


def test_shipped_student_runs_through_halo_detect(tmp_path):
    """A 320×320 crop needs no resize, so halo's input is exactly the
    reference's; both decode the same output tensor."""
    halo = halo_binary()
    with Image.open(FRAME) as im:
        image = np.asarray(im.convert("RGB").crop((200, 100, 200 + SIZE, 100 + SIZE)))
    Image.fromarray(image).save(tmp_path / "crop.png")
    threshold = 0.2
    ref = reference(SHIPPED, image, threshold)
    assert ref, "the shipped student finds nothing in the vtest crop"
    airframe = tmp_path / "eval.toml"
    airframe.write_text(
        eval_airframe(SHIPPED, teacher=False, imgsz=SIZE).replace(
            "score-threshold = 0.01", f"score-threshold = {threshold}"
        )
    )
    dets = halo_detect(halo, airframe, tmp_path / "crop.png")["detections"]
    assert len(dets) == len(ref), (dets, ref)
    ours = torch.tensor([d["box"] for d in dets], dtype=torch.float32)
    theirs = torch.tensor(np.stack([r[2] for r in ref]), dtype=torch.float32).clamp(0, SIZE)
    iou = box_iou(ours, theirs)
    for i, d in enumerate(dets):
        j = int(iou[i].argmax())
        assert iou[i, j] > 0.98 and d["class"] == CLASSES[ref[j][0]], (d, ref[j])
        assert abs(d["score"] - ref[j][1]) < 1e-3


def test_exported_student_loads_in_halo_detect(tmp_path):
    """Any fresh export (random weights) is accepted by the daemon's
    yolov8 path: exit 0, CONTRACT JSON, only the student's classes."""
    halo = halo_binary()
    torch.manual_seed(0)
    onnx_path = export_onnx(Student(StudentConfig(width=0.125, imgsz=SIZE)).eval(), tmp_path / "student.onnx")
    Image.fromarray(np.full((240, 400, 3), 90, np.uint8)).save(tmp_path / "grey.png")
    airframe = tmp_path / "eval.toml"
    airframe.write_text(eval_airframe(onnx_path, teacher=False, imgsz=SIZE))
    doc = halo_detect(halo, airframe, tmp_path / "grey.png")
    assert {d["class"] for d in doc["detections"]} <= set(CLASSES)
    assert set(doc["timing_ms"]) == {"pre", "infer", "post"}
