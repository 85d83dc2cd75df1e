import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from halo_train.capacity import group_members
from halo_train.classes import CLASSES
from halo_train.export import ExportError, YoloV8Output, export_onnx
from halo_train.prune import prune
from halo_train.student import Student, StudentConfig, num_anchors


def run_ort(path, x):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    (inp,) = sess.get_inputs()
    (out,) = sess.get_outputs()
    return inp, out, sess.run(None, {inp.name: x})[0]


def test_export_yolov8_layout_at_320(tmp_path):
    torch.manual_seed(0)
    model = Student(StudentConfig(width=0.125, imgsz=320)).eval()
    path = export_onnx(model, tmp_path / "student.onnx")
    graph = onnx.load(str(path))
    assert graph.opset_import[0].version >= 13
    x = np.random.default_rng(0).random((1, 3, 320, 320), dtype=np.float32)
    inp, out, y = run_ort(path, x)
    nc = len(CLASSES)
    assert num_anchors(320) == 40 * 40 + 20 * 20 + 10 * 10 == 2100
    assert y.shape == (1, 4 + nc, 2100)
    # One symbolic axis, the batch; the rest fixed.
    assert isinstance(inp.shape[0], str) and inp.shape[1:] == [3, 320, 320]
    assert isinstance(out.shape[0], str) and out.shape[1:] == [4 + nc, 2100]
    with torch.no_grad():
        ref = YoloV8Output(model)(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(y, ref, atol=1e-4, rtol=1e-4)
    assert (y[:, 2:4] >= 0).all()
    assert ((y[:, 4:] >= 0) & (y[:, 4:] <= 1)).all()
    # Centres of stride-8 anchors lie near their cell: box centre = anchor
    # + (r - l)/2, so the first anchor's centre is within the image.
    assert 0 <= y[0, 0, 0] <= 320 and 0 <= y[0, 1, 0] <= 320
    # Dynamic batch: two images give two identical rows for identical input.
    _, _, y2 = run_ort(path, np.concatenate([x, x]))
    assert y2.shape == (2, 4 + nc, 2100)
    np.testing.assert_allclose(y2[1], y[0], atol=1e-4, rtol=1e-4)


def test_pruned_student_exports(tmp_path):
    torch.manual_seed(3)
    model = Student(StudentConfig(width=0.125, imgsz=96)).eval()
    with torch.no_grad():
        for members in group_members(model).values():
            for m in members:
                m.bn.weight[::2] = 0.0
    small, _ = prune(model)
    path = export_onnx(small.eval(), tmp_path / "pruned.onnx")
    x = np.zeros((1, 3, 96, 96), dtype=np.float32)
    _, _, y = run_ort(path, x)
    assert y.shape == (1, 4 + len(CLASSES), num_anchors(96))


def test_export_rejects_old_opset(tmp_path):
    with pytest.raises(ExportError):
        export_onnx(Student(StudentConfig(width=0.125, imgsz=64)), tmp_path / "x.onnx", opset=11)
