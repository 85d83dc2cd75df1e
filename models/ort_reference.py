"""Run an ONNX model with onnxruntime-python on a raw float32 input (little-endian,
model layout) and write the first output as raw float32. Used by the Rust parity test
and the benchmark: same model, same input, same thread count.

usage: ort_reference.py MODEL INPUT.f32 SHAPE(comma) OUTPUT.f32 [--threads N] [--bench RUNS]
"""

import argparse
import json
import time

import numpy as np
import onnxruntime as ort


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("input")
    ap.add_argument("shape")
    ap.add_argument("output")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--bench", type=int, default=0, help="also time this many runs (after one warm-up)")
    args = ap.parse_args()
    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    shape = [int(d) for d in args.shape.split(",")]
    x = np.fromfile(args.input, dtype="<f4").reshape(shape)
    feed = {sess.get_inputs()[0].name: x}
    out = sess.run(None, feed)[0]
    out.astype("<f4").tofile(args.output)
    result = {"shape": list(out.shape), "onnxruntime": ort.__version__}
    if args.bench:
        times = []
        for _ in range(args.bench):
            t0 = time.perf_counter()
            sess.run(None, feed)
            times.append((time.perf_counter() - t0) * 1e3)
        result["infer_ms"] = {"mean": float(np.mean(times)), "p50": float(np.median(times)), "min": float(np.min(times))}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
