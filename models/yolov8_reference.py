"""Reference decode of an Ultralytics YOLOv8 ONNX output ([1, 4+nc, N]: cx cy w h, then
class scores, no objectness) written as raw float32; prints the candidates above a
threshold as JSON [x1, y1, x2, y2, score, class], in anchor order.

usage: yolov8_reference.py OUTPUT.f32 CHANNELS ANCHORS THRESHOLD
"""

import json
import sys

import numpy as np


def main():
    path, c, n, thr = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    out = np.fromfile(path, dtype="<f4").reshape(c, n).T  # (N, 4+nc)
    scores = out[:, 4:]
    cls = scores.argmax(axis=1)
    conf = scores[np.arange(n), cls]
    keep = conf >= thr
    xywh = out[keep, :4]
    xyxy = np.concatenate([xywh[:, :2] - xywh[:, 2:] / 2, xywh[:, :2] + xywh[:, 2:] / 2], axis=1)
    rows = [list(map(float, b)) + [float(s), int(k)] for b, s, k in zip(xyxy, conf[keep], cls[keep])]
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
