#!/usr/bin/env python3
"""A MAVSDK ground station that logs every message it decodes from halo, one
JSON line each: MAVSDK (libmav) is the second independent decoder of halo's
output. Usage: mavsdk_observer.py --url udpin://127.0.0.1:PORT --duration S --log FILE
"""
import argparse
import json
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mavlink_direct import MavlinkDirect


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--log", required=True)
    args = ap.parse_args()

    log = open(args.log, "w", buffering=1)
    lock = threading.Lock()
    t0 = time.monotonic()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(args.url)
    log.write(json.dumps({"t": 0.0, "type": "_START"}) + "\n")

    system = None
    while system is None and time.monotonic() - t0 < args.duration:
        systems = sdk.get_systems()
        system = systems[0] if systems else None
        time.sleep(0.05)
    if system is None:
        log.write(json.dumps({"t": time.monotonic() - t0, "type": "_NO_SYSTEM"}) + "\n")
        return 1
    direct = MavlinkDirect(system)

    def on_message(msg, _ud):
        rec = json.loads(msg.fields_json) if msg.fields_json else {}
        if "type" in rec:  # HEARTBEAT's own `type` field
            rec["mav_type"] = rec.pop("type")
        rec["t"] = time.monotonic() - t0
        rec["type"] = msg.message_name
        rec["_sysid"] = msg.system_id
        rec["_compid"] = msg.component_id
        with lock:
            log.write(json.dumps(rec) + "\n")

    direct.subscribe_message("", on_message)
    while time.monotonic() - t0 < args.duration:
        time.sleep(0.05)
    with lock:
        log.write(json.dumps({"t": time.monotonic() - t0, "type": "_END"}) + "\n")
    log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
