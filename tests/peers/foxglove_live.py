#!/usr/bin/env python3
"""An independent client of halo's live view, speaking the Foxglove WebSocket
protocol (subprotocol `foxglove.sdk.v1`) with the `websockets` package, and
decoding every message with the schema the server advertises: protobuf from
the advertised FileDescriptorSet (no Foxglove classes), JSON as JSON.

  collect URL --out FILE [--timeout S]
      Connect (retrying until the server is up), subscribe to every channel,
      decode until the server closes or the timeout, and write a summary.
  stuck URL [--hold S]
      Subscribe to everything, print `subscribed`, never read again.
  slow URL --out FILE --phase S [--control]
      A reading client on every channel for 2 phases of S seconds; at the
      start of phase 2 a second client subscribes to everything and never
      reads again (flow control stops its socket). Writes the latency samples
      (local time, pipeline counters) and when phase 2 began. `--control`:
      phase 2 without the stuck client (what the machine's noise alone does).
"""
import argparse
import base64
import contextlib
import io
import json
import math
import socket
import struct
import sys
import threading
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from PIL import Image
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01
# Connections close when the script ends.
CONNECTIONS = contextlib.ExitStack()


def open_ws(url, deadline, **kw):
    while True:
        try:
            return CONNECTIONS.enter_context(
                connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=5, **kw))
        except (OSError, TimeoutError) as e:
            if time.monotonic() > deadline:
                raise SystemExit(f"cannot connect to {url}: {e}")
            time.sleep(0.05)


def decoder(ch):
    """A function bytes -> decoded message, from the advertised schema."""
    enc, senc = ch["encoding"], ch.get("schemaEncoding")
    if enc == "json":
        return lambda b: json.loads(b)
    if enc != "protobuf" or senc != "protobuf":
        raise SystemExit(f"{ch['topic']}: unexpected encoding {enc}/{senc}")
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
    pool = descriptor_pool.DescriptorPool()
    files = list(fds.file)
    while files:  # dependencies first, whatever order they came in
        left = []
        for f in files:
            try:
                pool.Add(f)
            except (TypeError, KeyError):
                left.append(f)
        if len(left) == len(files):
            raise SystemExit(f"{ch['topic']}: schema files do not resolve")
        files = left
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
    return cls.FromString


class Client:
    def __init__(self, url, deadline, **kw):
        self.ws = open_ws(url, deadline, **kw)
        self.channels = {}  # id -> channel
        self.subs = {}  # subscription id -> (topic, decode)

    def handle_text(self, text):
        m = json.loads(text)
        if m.get("op") != "advertise":
            return
        new = []
        for ch in m["channels"]:
            self.channels[ch["id"]] = ch
            sid = len(self.subs) + 1
            self.subs[sid] = (ch["topic"], decoder(ch))
            new.append({"id": sid, "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def next(self, timeout):
        """(topic, decoded) of the next message; None on a text/other frame."""
        raw = self.ws.recv(timeout=timeout)
        if isinstance(raw, str):
            self.handle_text(raw)
            return None
        if raw[0] != OP_MESSAGE_DATA:
            return None
        sid, _ = struct.unpack_from("<IQ", raw, 1)
        topic, dec = self.subs[sid]
        return topic, dec(raw[13:])


def num(x):
    return "nan" if math.isnan(x) else ("inf" if math.isinf(x) else x)


def summarise(topic, m, out):
    if topic == "/halo/panorama":
        w, h = Image.open(io.BytesIO(m.data)).size
        out["panorama"].append({"format": m.format, "frame_id": m.frame_id,
                                "width": w, "height": h})
    elif topic == "/halo/detections":
        if m.points:
            out["detections"].append({
                "boxes": [[min(p.x for p in a.points), min(p.y for p in a.points),
                           max(p.x for p in a.points), max(p.y for p in a.points)]
                          for a in m.points],
                "texts": [t.text for t in m.texts]})
    elif topic == "/halo/sectors":
        out["scans"].append({"frame_id": m.frame_id, "start_angle": m.start_angle,
                             "end_angle": m.end_angle, "ranges": [num(r) for r in m.ranges]})
    elif topic == "/tf":
        r = m.rotation
        out["tf"].append({"parent": m.parent_frame_id, "child": m.child_frame_id,
                          "rotation": [r.x, r.y, r.z, r.w]})
    elif topic == "/halo/health":
        out["logs"].append({"level": m.level, "message": m.message, "name": m.name})
    elif topic == "/halo/latency":
        out["latency"].append(m)
    elif topic == "/gcs/targets":
        out.setdefault("gcs_targets", []).append(json.loads(m.geojson))
    elif topic == "/gcs/vehicles":
        out.setdefault("gcs_vehicles", []).append(
            {"id": m.frame_id, "lat": m.latitude, "lon": m.longitude, "heading": m.heading})
    elif topic == "/gcs/mosaic":
        w, h = Image.open(io.BytesIO(m.data)).size
        out.setdefault("gcs_mosaic", []).append({"format": m.format, "width": w, "height": h})


def collect(a):
    deadline = time.monotonic() + a.timeout
    c = Client(a.url, deadline)
    out = {"panorama": [], "detections": [], "scans": [], "tf": [], "logs": [], "latency": []}
    counts = {}
    while time.monotonic() < deadline:
        try:
            got = c.next(timeout=max(0.1, deadline - time.monotonic()))
        except TimeoutError:
            break
        except Exception:  # the server closed: the replay ended
            break
        if got:
            counts[got[0]] = counts.get(got[0], 0) + 1
            summarise(got[0], got[1], out)
    out["channels"] = {ch["topic"]: {"encoding": ch["encoding"], "schemaName": ch["schemaName"],
                                     "schemaEncoding": ch.get("schemaEncoding"),
                                     "count": counts.get(ch["topic"], 0)}
                       for ch in c.channels.values()}
    with open(a.out, "w") as f:
        json.dump(out, f)


def stuck_client(url, deadline):
    """Subscribes to everything, then never reads again: a tiny receive
    buffer, and flow control after one queued frame."""
    port = int(url.rsplit(":", 1)[1])
    while True:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            sock.connect(("127.0.0.1", port))
            break
        except OSError:
            sock.close()
            if time.monotonic() > deadline:
                raise SystemExit(f"cannot connect to {url}")
            time.sleep(0.05)
    c = Client(url, deadline, sock=sock, max_queue=1)
    while not c.channels:
        c.next(timeout=30)
    return c


def stuck(a):
    stuck_client(a.url, time.monotonic() + 120)
    print("subscribed", flush=True)
    time.sleep(a.hold)


def slow(a):
    deadline = time.monotonic() + 60
    good = Client(a.url, deadline)
    samples, stop = [], threading.Event()
    t0 = time.monotonic()

    def read():
        while not stop.is_set():
            try:
                got = good.next(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:
                return
            if got and got[0] == "/halo/latency":
                samples.append([time.monotonic() - t0, got[1]])

    th = threading.Thread(target=read, daemon=True)
    th.start()
    # Phase 1 starts with the first latency sample (the pipeline is running).
    while not samples and time.monotonic() < deadline:
        time.sleep(0.05)
    start1 = time.monotonic() - t0
    time.sleep(a.phase)
    # The stuck client: a tiny receive buffer, flow control after one frame.
    if a.control:
        time.sleep(a.phase)
        with open(a.out, "w") as f:
            json.dump({"start1": start1, "start2": start1 + a.phase,
                       "end": time.monotonic() - t0, "samples": samples}, f)
        return
    stuck = stuck_client(a.url, deadline)
    start2 = time.monotonic() - t0
    time.sleep(a.phase)
    stop.set()
    th.join(2)
    with open(a.out, "w") as f:
        json.dump({"start1": start1, "start2": start2, "end": time.monotonic() - t0,
                   "samples": samples}, f)
    stuck.ws.close()


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("url")
    c.add_argument("--out", required=True)
    c.add_argument("--timeout", type=float, default=60)
    s = sub.add_parser("slow")
    s.add_argument("url")
    s.add_argument("--out", required=True)
    s.add_argument("--phase", type=float, default=5)
    s.add_argument("--control", action="store_true", help="no stuck client (a baseline)")
    k = sub.add_parser("stuck")
    k.add_argument("url")
    k.add_argument("--hold", type=float, default=300)
    a = p.parse_args()
    {"collect": collect, "slow": slow, "stuck": stuck}[a.cmd](a)


if __name__ == "__main__":
    sys.exit(main())
