#!/usr/bin/env python3
"""A fake PX4 / ArduPilot autopilot built on pymavlink, for halo's link tests.

It streams HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED, DISTANCE_SENSOR and
GLOBAL_POSITION_INT, answers SET_MESSAGE_INTERVAL with COMMAND_ACK, follows a
mode schedule, and logs every message it receives as one JSON line so the Rust
test can check what halo sent. Optional abuse: random bytes and a flood of
pre-encoded frames (bad CRC, truncated, unknown ids, a second autopilot).
Fault injection for the HIL suite: `--reboot-at T --reboot-gap G` goes silent
for G seconds at T, then comes back as a new boot (time_boot_ms from 0).
"""
import argparse
import json
import os
import random
import select
import struct
import sys
import time
import tty

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

PX4_MODES = {  # name -> (main, sub)
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
COPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6}


def custom_mode(flavour, name):
    if flavour == "px4":
        main, sub = PX4_MODES[name]
        return (main << 16) | (sub << 24)
    return COPTER_MODES[name]


class PtyLink(mavutil.mavfile):
    """The master side of a pseudo-terminal: halo opens the slave as its serial port."""

    def __init__(self, master_fd, sysid):
        os.set_blocking(master_fd, False)
        mavutil.mavfile.__init__(self, master_fd, "pty", source_system=sysid, source_component=1)

    def recv(self, n=None):
        try:
            return os.read(self.fd, n or 512)
        except (BlockingIOError, OSError):
            return b""

    def write(self, buf):
        try:
            os.write(self.fd, buf)
        except (BlockingIOError, OSError):
            pass


def open_link(url, sysid, log_path):
    if url.startswith("pty:"):
        # pty:FILE — make a pseudo-terminal and write its slave path to FILE.
        master, slave = os.openpty()
        tty.setraw(slave)
        path = os.ttyname(slave)
        with open(url[4:] + ".tmp", "w") as f:
            f.write(path)
        os.rename(url[4:] + ".tmp", url[4:])
        conn = PtyLink(master, sysid)
        conn._slave = slave  # keep it open so the master does not see a hangup
        return conn
    return mavutil.mavlink_connection(url, source_system=sysid, source_component=1,
                                      dialect="common")


def parse_schedule(text):
    out = []
    for item in text.split(","):
        name, at = item.rsplit(":", 1)
        out.append((float(at), name))
    return sorted(out)


def flood_frames(count, seed):
    """Pre-encoded hostile traffic: valid foreign-autopilot heartbeats, bad CRCs,
    truncated frames and unknown message ids."""
    rnd = random.Random(seed)
    foreign = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    frames = []
    for i in range(count):
        kind = i % 4
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        att = mavlink.MAVLink_attitude_message(i, 9.0, 9.0, 9.0, 0, 0, 0)
        raw = bytearray((hb if i % 8 == 0 else att).pack(foreign))
        if kind == 1:
            raw[-1] ^= 0xFF  # wrong CRC
        elif kind == 2:
            raw = raw[: rnd.randint(3, len(raw) - 1)]  # truncated
        elif kind == 3:
            # An id no dialect defines, CRC computed without extra byte.
            payload = bytes(rnd.getrandbits(8) for _ in range(8))
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, i & 0xFF, 42, 1,
                              0xFFFF & 60001, 0)
            raw = bytearray(hdr + payload + b"\x00\x00")
        frames.append(bytes(raw))
    return frames


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--flavour", choices=["px4", "ardupilot"], default="px4")
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--modes", default="POSCTL:0")
    ap.add_argument("--armed", action="store_true")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--log", required=True)
    ap.add_argument("--hb-hz", type=float, default=2.0)
    ap.add_argument("--sign-key", help="64 hex chars: sign outgoing, require signed incoming")
    ap.add_argument("--sign-link-id", type=int, default=7)
    ap.add_argument("--no-sign-outgoing", action="store_true")
    ap.add_argument("--drop-first-interval-request", action="store_true")
    ap.add_argument("--garbage-bytes", type=int, default=0)
    ap.add_argument("--flood-rate", type=float, default=0.0, help="hostile frames per second")
    ap.add_argument("--abuse-after", type=float, default=1.0,
                    help="seconds of clean traffic first, so the real autopilot is followed")
    ap.add_argument("--reboot-at", type=float, default=-1.0,
                    help="seconds: go silent here (an autopilot rebooting)")
    ap.add_argument("--reboot-gap", type=float, default=2.0,
                    help="seconds of silence; then a new boot, time_boot_ms from 0")
    args = ap.parse_args()

    conn = open_link(args.url, args.sysid, args.log)
    if args.sign_key:
        key = bytes.fromhex(args.sign_key)
        conn.setup_signing(key, sign_outgoing=not args.no_sign_outgoing,
                           allow_unsigned_callback=None, link_id=args.sign_link_id)
    log = open(args.log, "w", buffering=1)
    schedule = parse_schedule(args.modes)
    autopilot = mavlink.MAV_AUTOPILOT_PX4 if args.flavour == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    flood = flood_frames(512, 1) if args.flood_rate > 0 else []
    garbage_left = args.garbage_bytes
    garbage_sent = 0
    rnd = random.Random(2)
    seen_requests = set()

    t0 = time.monotonic()
    nxt = {"hb": 0.0, "att": 0.0, "pos": 0.0, "rng": 0.0, "gpi": 0.0, "abuse": args.abuse_after}
    periods = {"hb": 1.0 / args.hb_hz, "att": 0.05, "pos": 0.1, "rng": 0.1, "gpi": 0.2, "abuse": 0.01}
    mode_name = schedule[0][1]
    flood_i = 0
    boot_t0 = 0.0  # peer time of the current boot
    rebooted = False
    log.write(json.dumps({"t": 0.0, "type": "_MODE", "mode": mode_name}) + "\n")

    def send(msg):
        try:
            conn.mav.send(msg)
        except OSError:
            pass  # udpin peer not known yet, or halo gone for a moment

    while True:
        now = time.monotonic() - t0
        if now >= args.duration:
            break
        current = [n for at, n in schedule if at <= now][-1]
        if current != mode_name:
            mode_name = current
            log.write(json.dumps({"t": now, "type": "_MODE", "mode": mode_name}) + "\n")
        silent = False
        if args.reboot_at >= 0 and not rebooted and now >= args.reboot_at:
            if now < args.reboot_at + args.reboot_gap:
                silent = True  # rebooting: nothing goes out, what arrives is still logged
            else:
                rebooted = True
                boot_t0 = now
                log.write(json.dumps({"t": now, "type": "_REBOOT"}) + "\n")
        boot_ms = int((now - boot_t0) * 1000) & 0xFFFFFFFF
        if silent:
            for k in ("hb", "att", "pos", "rng", "gpi"):
                nxt[k] = max(nxt[k], args.reboot_at + args.reboot_gap)
        elif now >= nxt["hb"]:
            nxt["hb"] += periods["hb"]
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if args.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, autopilot, base,
                custom_mode(args.flavour, mode_name), mavlink.MAV_STATE_ACTIVE, 3))
        if not silent and now >= nxt["att"]:
            nxt["att"] += periods["att"]
            send(mavlink.MAVLink_attitude_message(boot_ms, 0.1, -0.2, 1.5, 0.01, 0.02, 0.03))
        if not silent and now >= nxt["pos"]:
            nxt["pos"] += periods["pos"]
            send(mavlink.MAVLink_local_position_ned_message(boot_ms, 1.0, 2.0, -3.0, 0.5, 0.0, -0.1))
        if not silent and now >= nxt["rng"]:
            nxt["rng"] += periods["rng"]
            send(mavlink.MAVLink_distance_sensor_message(
                boot_ms, 10, 4000, 250, mavlink.MAV_DISTANCE_SENSOR_LASER, 0,
                mavlink.MAV_SENSOR_ROTATION_PITCH_270, 255))
        if not silent and now >= nxt["gpi"]:
            nxt["gpi"] += periods["gpi"]
            send(mavlink.MAVLink_global_position_int_message(
                boot_ms, 473977420, 85455940, 491000, 3000, 50, 0, -10, 9000))
        if (args.flood_rate > 0 or garbage_left > 0) and now >= nxt["abuse"]:
            nxt["abuse"] += periods["abuse"]
            # Ten frames per datagram keeps Python's syscall cost low enough for 10k/s.
            due = int(args.flood_rate * periods["abuse"])
            while due > 0:
                k = min(10, due)
                conn.write(b"".join(flood[(flood_i + j) % len(flood)] for j in range(k)))
                flood_i += k
                due -= k
            if garbage_left > 0:
                # Spread the random bytes over 80 % of the abuse window, in datagrams <= 1400 B.
                window = max(0.1, (args.duration - args.abuse_after) * 0.8)
                quota = min(garbage_left, int(args.garbage_bytes * periods["abuse"] / window) + 1)
                while quota > 0:
                    chunk = min(quota, 1400)
                    conn.write(rnd.randbytes(chunk))
                    garbage_left -= chunk
                    garbage_sent += chunk
                    quota -= chunk

        wait = max(0.0, min(nxt.values()) - (time.monotonic() - t0))
        try:
            ready = select.select([conn.fd], [], [], min(wait, 0.05))[0] if conn.fd is not None else []
        except (OSError, ValueError):
            ready = []
            time.sleep(min(wait, 0.01))
        if not ready:
            continue
        while True:
            try:
                msg = conn.recv_msg()
            except (OSError, ConnectionError):
                msg = None
            if msg is None:
                break
            t = msg.get_type()
            if t == "BAD_DATA":
                continue
            rec = msg.to_dict()
            if "type" in rec:  # a field named `type` (HEARTBEAT): keep it apart
                rec["mav_type"] = rec.pop("type")
            rec["t"] = time.monotonic() - t0
            rec["type"] = t
            rec["_sysid"] = msg.get_srcSystem()
            rec["_compid"] = msg.get_srcComponent()
            rec["_signed"] = bool(msg.get_signed())
            rec["_mode"] = mode_name
            log.write(json.dumps(rec) + "\n")
            if t == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                key = int(msg.param1)
                if args.drop_first_interval_request and key not in seen_requests:
                    seen_requests.add(key)
                    continue
                seen_requests.add(key)
                send(mavlink.MAVLink_command_ack_message(
                    msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0,
                    msg.get_srcSystem(), msg.get_srcComponent()))

    sig = conn.mav.signing
    log.write(json.dumps({"t": time.monotonic() - t0, "type": "_END",
                          "goodsig": sig.goodsig_count, "badsig": sig.badsig_count,
                          "unsigned": sig.unsigned_count, "reject": sig.reject_count,
                          "flood_sent": flood_i, "garbage_sent": garbage_sent}) + "\n")
    log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
