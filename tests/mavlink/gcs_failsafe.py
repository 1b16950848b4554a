"""The ground-station failsafe from a pymavlink ground station: it sends its HEARTBEAT at 2 Hz,
uploads a straight mission, sets AUTO and arms, keeps sending while the rover drives (no
failsafe may trip then), falls silent, and watches for the gateway's failsafe STATUSTEXT,
HOLD in its HEARTBEAT and the rover coming to rest; then sends again and waits for the
failsafe to clear. Prints a JSON summary.

usage: gcs_failsafe.py --link udpout:127.0.0.1:PORT --east METRES --drive SECONDS
"""

import argparse
import json
import math
import os
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

L = mavutil.mavlink


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    p.add_argument("--east", type=float, default=8.0)
    p.add_argument("--drive", type=float, default=2.5, help="seconds driven with heartbeats")
    a = p.parse_args()
    m = mavutil.mavlink_connection(a.link, source_system=255, source_component=190, dialect="common")
    out = {"texts": []}
    beating = True
    next_beat = 0.0
    last_beat = 0.0

    def recv(types, timeout=5.0):
        nonlocal next_beat, last_beat
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if beating and time.monotonic() >= next_beat:
                m.mav.heartbeat_send(L.MAV_TYPE_GCS, L.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_beat = time.monotonic()
                next_beat = last_beat + 0.5
            msg = m.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                out["texts"].append([round(time.monotonic(), 3), msg.text])
            if msg.get_type() in types:
                return msg
        return None

    if recv(["HEARTBEAT"], 10.0) is None:
        print(json.dumps({"error": "no heartbeat"}))
        return 1
    m.mav.mission_count_send(1, 1, 1)
    req = recv(["MISSION_REQUEST_INT", "MISSION_REQUEST"])
    if req is None:
        print(json.dumps({"error": "no mission request"}))
        return 1
    m.mav.mission_item_int_send(1, 1, 0, L.MAV_FRAME_LOCAL_NED, L.MAV_CMD_NAV_WAYPOINT,
                                0, 1, 0, 0, 0, 0, 0, int(a.east * 1e4), 0.0)
    ack = recv(["MISSION_ACK"])
    out["mission_ack"] = ack.type if ack else None
    m.mav.command_long_send(1, 1, L.MAV_CMD_DO_SET_MODE, 0, L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10, 0, 0, 0, 0, 0)
    out["auto"] = getattr(recv(["COMMAND_ACK"]), "result", None)
    m.mav.command_long_send(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    out["arm"] = getattr(recv(["COMMAND_ACK"]), "result", None)

    # Driving with heartbeats: the failsafe must not trip.
    moving_since = None
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        pos = recv(["LOCAL_POSITION_NED"], 1.0)
        if pos is None:
            continue
        if math.hypot(pos.vx, pos.vy) > 0.3 and moving_since is None:
            moving_since = time.monotonic()
        if moving_since is not None and time.monotonic() - moving_since > a.drive:
            break
    out["moved"] = moving_since is not None
    out["texts_while_heard"] = [t for _, t in out["texts"] if "failsafe" in t]

    # Silence.
    beating = False
    silent_at = time.monotonic()
    tripped = None
    end = silent_at + 15.0
    while tripped is None and time.monotonic() < end:
        recv(["STATUSTEXT"], 0.5)
        tripped = next((t for t, x in out["texts"] if x.startswith("failsafe:")), None)
    # From our last heartbeat, the silence the gateway sees.
    out["tripped_after_s"] = None if tripped is None else round(tripped - last_beat, 3)
    hb = recv(["HEARTBEAT"], 3.0)
    out["mode_after"] = hb.custom_mode if hb else None
    # At rest within a few seconds of the controlled stop.
    speed = None
    end = time.monotonic() + 6.0
    while time.monotonic() < end:
        pos = recv(["LOCAL_POSITION_NED"], 1.0)
        if pos is not None:
            speed = math.hypot(pos.vx, pos.vy)
            if speed < 0.01:
                break
    out["speed_after"] = speed

    # Heard again: cleared.
    beating = True
    end = time.monotonic() + 5.0
    while time.monotonic() < end and not any("failsafe cleared" in x for _, x in out["texts"]):
        recv(["STATUSTEXT"], 0.5)
    out["cleared"] = any("failsafe cleared" in x for _, x in out["texts"])
    out["texts"] = [x for _, x in out["texts"]]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
