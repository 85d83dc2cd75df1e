"""Decode a raw MAVLink 2 capture (halo's `file:PATH` link) with pymavlink,
independently of halo's own decoder; prints one JSON object per frame.

usage: mavlink_capture.py CAPTURE
"""
import json
import os
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402


def main() -> int:
    data = open(sys.argv[1], "rb").read()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = False
    for m in mav.parse_buffer(data) or []:
        out = {
            "type": m.get_type(),
            "sysid": m.get_srcSystem(),
            "compid": m.get_srcComponent(),
            "seq": m.get_seq(),
        }
        if out["type"] == "OBSTACLE_DISTANCE":
            out["distances"] = list(m.distances)
            out["time_usec"] = m.time_usec
            out["increment"] = m.increment
            out["frame"] = m.frame
        elif out["type"] == "HEARTBEAT":
            out["mavtype"] = m.type
            out["system_status"] = m.system_status
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
