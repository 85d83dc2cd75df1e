"""OpenCV reference for the stitch benchmark: the same remap + weighted blend
as halo's stitcher, from the remap tables the Rust bench exported.

Usage: stitch_opencv.py DIR  (minimum and median over the frames; DIR holds meta.json, cam<i>.rgb, map<i>_{x,y,w}.f32,
and receives opencv.rgb). Prints one JSON line with timings in milliseconds.
"""
import json
import sys
import time

import cv2
import numpy as np


def load(d):
    meta = json.load(open(f"{d}/meta.json"))
    w, h = meta["width"], meta["height"]
    cams = []
    for i, c in enumerate(meta["cameras"]):
        frame = np.fromfile(f"{d}/cam{i}.rgb", np.uint8).reshape(c["height"], c["width"], 3)
        mx = np.fromfile(f"{d}/map{i}_x.f32", np.float32).reshape(h, w)
        my = np.fromfile(f"{d}/map{i}_y.f32", np.float32).reshape(h, w)
        wt = np.fromfile(f"{d}/map{i}_w.f32", np.float32).reshape(h, w)
        # Remap only the columns this camera contributes to (its region of
        # interest), as halo's LUT does, so OpenCV is not charged for the rest.
        cols = np.nonzero((wt > 0).any(axis=0))[0]
        spans = []
        if cols.size:
            breaks = np.nonzero(np.diff(cols) > 1)[0]
            starts = np.concatenate(([cols[0]], cols[breaks + 1]))
            ends = np.concatenate((cols[breaks], [cols[-1]])) + 1
            spans = list(zip(starts.tolist(), ends.tolist()))
        parts = []
        for x0, x1 in spans:
            # Fixed-point maps, converted once (OpenCV's fast path).
            m1, m2 = cv2.convertMaps(np.ascontiguousarray(mx[:, x0:x1]), np.ascontiguousarray(my[:, x0:x1]), cv2.CV_16SC2)
            w3 = np.repeat(wt[:, x0:x1, None], 3, axis=2).astype(np.float32)
            parts.append((x0, x1, m1, m2, w3))
        cams.append((frame, parts))
    return meta, w, h, cams


def stitch(w, h, cams, acc):
    acc[:] = 0
    for frame, parts in cams:
        for x0, x1, m1, m2, w3 in parts:
            r = cv2.remap(frame, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            cv2.accumulateProduct(r.astype(np.float32), w3, acc[:, x0:x1])
    return cv2.convertScaleAbs(acc)


def bench(w, h, cams, frames, clock):
    acc = np.zeros((h, w, 3), np.float32)
    out = stitch(w, h, cams, acc)
    times = []
    for _ in range(frames):
        t = clock()
        out = stitch(w, h, cams, acc)
        times.append((clock() - t) * 1e3)
    return float(np.min(times)), float(np.median(times)), out


def main():
    d = sys.argv[1]
    meta, w, h, cams = load(d)
    frames = meta["frames"]
    cv2.setNumThreads(1)
    # Single-threaded: CPU time of this thread, as the Rust side measures it.
    single, single_med, out = bench(w, h, cams, frames, time.thread_time)
    cv2.setNumThreads(meta["threads"])
    multi, multi_med, _ = bench(w, h, cams, frames, time.perf_counter)
    out.tofile(f"{d}/opencv.rgb")
    print(json.dumps({"opencv_single_ms": single, "opencv_single_median_ms": single_med,
                      "opencv_multi_ms": multi, "opencv_multi_median_ms": multi_med,
                      "opencv_version": cv2.__version__}))


if __name__ == "__main__":
    main()
