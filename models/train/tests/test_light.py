import numpy as np
import onnxruntime as ort
import torch

from halo_train.capacity import group_members, layer_costs
from halo_train.classes import CLASSES
from halo_train.export import YoloV8Output, export_onnx
from halo_train.light import EMA, GSConv
from halo_train.prune import prune
from halo_train.student import Student, StudentConfig, num_anchors


def test_lightweight_switch_builds_ema_and_gs_neck():
    plain = Student(StudentConfig(width=0.125, imgsz=64))
    light = Student(StudentConfig(width=0.125, imgsz=64, lightweight=True))
    assert plain.ema is None and not plain.frozen
    assert isinstance(light.ema, EMA) and isinstance(light.n3, GSConv)
    assert light.frozen and not (light.frozen & set(group_members(light)))
    boxes, logits = light(torch.rand(1, 3, 64, 64))
    assert boxes.shape == (1, num_anchors(64), 4) and logits.shape == (1, num_anchors(64), len(CLASSES))
    assert sum(c.flops for c in layer_costs(light, 64)) < sum(c.flops for c in layer_costs(plain, 64))


def test_lightweight_prunes_around_frozen_modules():
    torch.manual_seed(4)
    net = Student(StudentConfig(width=0.125, imgsz=64, lightweight=True)).eval()
    with torch.no_grad():
        for members in group_members(net).values():
            for m in members:
                m.bn.weight[1::2] = 0.0
                m.bn.bias[1::2] = 0.0
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        want = net(x)
    small, keep = prune(net)
    assert all(small.widths[g] == net.widths[g] for g in net.frozen)
    assert any(small.widths[g] < net.widths[g] for g in keep)
    with torch.no_grad():
        got = small.eval()(x)
    torch.testing.assert_close(got[0], want[0], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(got[1], want[1], atol=1e-4, rtol=1e-4)


def test_lightweight_exports(tmp_path):
    torch.manual_seed(5)
    model = Student(StudentConfig(width=0.125, imgsz=96, lightweight=True)).eval()
    path = export_onnx(model, tmp_path / "light.onnx")
    x = np.random.default_rng(1).random((2, 3, 96, 96), dtype=np.float32)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    y = sess.run(None, {"images": x})[0]
    assert y.shape == (2, 4 + len(CLASSES), num_anchors(96))
    with torch.no_grad():
        ref = YoloV8Output(model)(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(y, ref, atol=1e-4, rtol=1e-4)
