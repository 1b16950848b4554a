"""A ground station written with pymavlink: waits for the gateway's GROUND_ROVER heartbeat,
uploads a mission of local NED waypoints (MISSION_COUNT → MISSION_REQUEST_INT →
MISSION_ITEM_INT → MISSION_ACK), deliberately ignoring the first request for item 1 once so
the gateway must ask again, reads the mission back, arms with COMMAND_LONG, then follows
MISSION_CURRENT / MISSION_ITEM_REACHED and LOCAL_POSITION_NED until the last item is
reached. Signs with --key and accepts only signed messages. Prints a JSON summary.

Then restarts the mission with MISSION_SET_CURRENT and clears it with MISSION_CLEAR_ALL.

usage: gcs.py --link udpout:127.0.0.1:PORT --points '[[n, e], ...]' [--key HEX]
              [--restart-from SEQ]
"""

import argparse
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

L = mavutil.mavlink


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    p.add_argument("--points", required=True)
    p.add_argument("--key")
    p.add_argument("--timeout", type=float, default=90.0)
    p.add_argument("--restart-from", type=int, default=0)
    a = p.parse_args()
    points = json.loads(a.points)
    m = mavutil.mavlink_connection(a.link, source_system=255, source_component=190, dialect="common")
    if a.key:
        m.setup_signing(bytes.fromhex(a.key), sign_outgoing=True, allow_unsigned_callback=None, link_id=0)
    out = {"rerequests": 0, "current": [], "reached": [], "downloaded": None}
    deadline = time.monotonic() + a.timeout

    def recv(types, timeout=5.0):
        end = min(time.monotonic() + timeout, deadline)
        while time.monotonic() < end:
            msg = m.recv_match(type=types, blocking=True, timeout=0.1)
            if msg is not None:
                return msg
        return None

    # Our heartbeat first: the gateway's udpin link answers whoever spoke last.
    hb = None
    while hb is None and time.monotonic() < deadline:
        m.mav.heartbeat_send(L.MAV_TYPE_GCS, L.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = recv(["HEARTBEAT"], 1.0)
    if hb is None:
        print(json.dumps({"error": "no heartbeat"}))
        return 1
    out["vehicle_type"] = hb.type
    # A command id the dialect does not know, answered on the signed link.
    m.mav.command_long_send(1, 1, 55555, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["unknown_command"] = [ack.command, ack.result] if ack else None

    m.mav.mission_count_send(1, 1, len(points))
    skipped = False
    ack = None
    while ack is None:
        msg = recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
        if msg is None:
            print(json.dumps({"error": "upload stalled", **out}))
            return 1
        if msg.get_type() == "MISSION_ACK":
            ack = msg.type
            break
        if msg.seq == 1 and not skipped:
            skipped = True  # pretend the request was lost: the gateway must ask again
            continue
        if msg.seq == 1:
            out["rerequests"] += 1
        n, e = points[msg.seq]
        m.mav.mission_item_int_send(1, 1, msg.seq, L.MAV_FRAME_LOCAL_NED, L.MAV_CMD_NAV_WAYPOINT,
                                    0, 1, 0, 0, 0, 0, int(n * 1e4), int(e * 1e4), 0.0)
    out["ack"] = ack

    # Read the mission back.
    m.mav.mission_request_list_send(1, 1)
    count = recv(["MISSION_COUNT"])
    items = []
    for seq in range(count.count if count else 0):
        m.mav.mission_request_int_send(1, 1, seq)
        item = recv(["MISSION_ITEM_INT"])
        items.append([item.x / 1e4, item.y / 1e4] if item else None)
    m.mav.mission_ack_send(1, 1, L.MAV_MISSION_ACCEPTED)
    out["downloaded"] = items

    # An upload alone never moves the rover: AUTO (ArduPilot Rover's 10), then arm, starts it.
    m.mav.command_long_send(1, 1, L.MAV_CMD_DO_SET_MODE, 0, L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10, 0, 0, 0, 0, 0)
    cmd = recv(["COMMAND_ACK"])
    out["auto_result"] = cmd.result if cmd else None
    m.mav.command_long_send(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    cmd = recv(["COMMAND_ACK"])
    out["arm_result"] = cmd.result if cmd else None

    last = len(points) - 1
    position = None
    while time.monotonic() < deadline:
        msg = recv(["MISSION_CURRENT", "MISSION_ITEM_REACHED", "LOCAL_POSITION_NED"], 1.0)
        if msg is None:
            continue
        t = msg.get_type()
        if t == "MISSION_CURRENT" and (not out["current"] or out["current"][-1] != msg.seq):
            out["current"].append(msg.seq)
        elif t == "MISSION_ITEM_REACHED" and msg.seq not in out["reached"]:
            out["reached"].append(msg.seq)
        elif t == "LOCAL_POSITION_NED":
            position = [msg.x, msg.y]
        if last in out["reached"] and position is not None:
            # A second for the rover to settle, then its held position.
            settle = time.monotonic() + 1.0
            while time.monotonic() < settle:
                msg = recv(["LOCAL_POSITION_NED"], 0.2)
                if msg is not None:
                    position = [msg.x, msg.y]
            break
    out["position"] = position

    # MISSION_SET_CURRENT: the gateway answers MISSION_CURRENT and, in AUTO, drives the
    # mission again from that item.
    m.mav.mission_set_current_send(1, 1, a.restart_from)
    out["set_current"] = None
    end = time.monotonic() + 3.0
    while out["set_current"] != a.restart_from and time.monotonic() < end:
        cur = recv(["MISSION_CURRENT"], 0.5)  # the 1 Hz report of item 3 may come first
        out["set_current"] = cur.seq if cur else out["set_current"]

    def heartbeat_mode():
        hb = recv(["HEARTBEAT"], 1.5)
        return hb.custom_mode if hb else None

    def moved(timeout):
        """The largest distance from the first LOCAL_POSITION_NED within `timeout`."""
        first, far, end = None, 0.0, time.monotonic() + timeout
        while time.monotonic() < end:
            msg = recv(["LOCAL_POSITION_NED"], 0.5)
            if msg is None:
                continue
            first = first or (msg.x, msg.y)
            far = max(far, ((msg.x - first[0]) ** 2 + (msg.y - first[1]) ** 2) ** 0.5)
        return far

    out["mode_auto"] = heartbeat_mode()
    out["moved_again"] = moved(3.0)
    # MISSION_CLEAR_ALL: acknowledged, HOLD, and a controlled stop to rest.
    m.mav.mission_clear_all_send(1, 1)
    ack = recv(["MISSION_ACK"])
    out["clear_ack"] = ack.type if ack else None
    out["mode_after_clear"] = heartbeat_mode()
    time.sleep(4.0)
    out["moved_after_stop"] = moved(1.0)
    m.mav.mission_request_list_send(1, 1)
    count = recv(["MISSION_COUNT"])
    out["count_after_clear"] = count.count if count else None
    sig = m.mav.signing
    out["goodsig"], out["badsig"] = sig.goodsig_count, sig.badsig_count
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
