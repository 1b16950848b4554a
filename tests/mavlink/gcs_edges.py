"""The mission protocol's edges as ground stations meet them, with pymavlink against the
gateway's ground-station link (home at 47.0, 8.0). Used by gateway/tests/mavlink_interop.rs:

    gcs_edges.py --link udpout:127.0.0.1:PORT

- a legacy float MISSION_ITEM upload in MAV_FRAME_GLOBAL_RELATIVE_ALT (what MAVProxy and QGC
  send by default) with a DO_CHANGE_SPEED and a camera item (accepted, skipped, said);
- MISSION_CURRENT with the mission's size and state; a legacy download in the same frame;
- a MISSION_CLEAR_ALL addressed to system 42, fence and rally uploads and clears: the mission
  stays; a mission with a NAV_LAND or a latitude of 95° is refused with the reason;
- MISSION_SET_CURRENT past the end is answered with the unchanged MISSION_CURRENT and a
  STATUSTEXT; DO_SET_MISSION_CURRENT and MISSION_START are acknowledged;
- a message interval of 3.4e38 µs is denied, ARM_DISARM with param1 2, -1 or NaN is
  unsupported, and the link answers after both.

Prints a JSON summary."""

import argparse
import json
import os
import sys
import struct
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

L = mavutil.mavlink
FENCE, RALLY = L.MAV_MISSION_TYPE_FENCE, L.MAV_MISSION_TYPE_RALLY


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    a = p.parse_args()
    m = mavutil.mavlink_connection(a.link, source_system=255, source_component=190, dialect="common")
    texts = []

    def recv(types, timeout=3.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = m.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                # MAVLink 2 chunks: one text per id, in chunk_seq order.
                if msg.id and texts and texts[-1][0] == msg.id:
                    texts[-1][1] += msg.text
                else:
                    texts.append([msg.id, msg.text])
            if msg.get_type() in types:
                return msg
        return None

    hb = None
    while hb is None:
        m.mav.heartbeat_send(L.MAV_TYPE_GCS, L.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = recv(["HEARTBEAT"], 1.0)

    def upload(items, legacy=True):
        """items: (frame, command, param2, x, y) — x, y in degrees or metres."""
        m.mav.mission_count_send(1, 1, len(items))
        while True:
            msg = recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
            if msg is None or msg.get_type() == "MISSION_ACK":
                return msg.type if msg else None
            frame, command, param2, x, y = items[msg.seq]
            if legacy:
                m.mav.mission_item_send(1, 1, msg.seq, frame, command, 0, 1, 0, param2, 0, 0, x, y, 5.0)
            else:
                m.mav.mission_item_int_send(1, 1, msg.seq, frame, command, 0, 1, 0, param2, 0, 0,
                                            int(x * 1e7), int(y * 1e7), 5.0)

    def count():
        m.mav.mission_request_list_send(1, 1)
        c = recv(["MISSION_COUNT"])
        return c.count if c else None

    out = {}
    rel = L.MAV_FRAME_GLOBAL_RELATIVE_ALT
    mission = [
        (L.MAV_FRAME_MISSION, L.MAV_CMD_DO_CHANGE_SPEED, 0.5, 0, 0),
        (rel, L.MAV_CMD_NAV_WAYPOINT, 0, 47.0, 8.00005),  # 3.8 m east of home
        (L.MAV_FRAME_MISSION, L.MAV_CMD_DO_DIGICAM_CONTROL, 0, 0, 0),
        (rel, L.MAV_CMD_NAV_WAYPOINT, 0, 47.0, 8.0001),
    ]
    out["legacy_ack"] = upload(mission)
    cur = recv(["MISSION_CURRENT"])
    out["current"] = [cur.seq, cur.total, cur.mission_state] if cur else None
    m.mav.mission_request_send(1, 1, 3)
    item = recv(["MISSION_ITEM"])
    out["download"] = [item.frame, round(item.x, 6), round(item.y, 6)] if item else None
    m.mav.mission_ack_send(1, 1, L.MAV_MISSION_ACCEPTED)

    m.mav.mission_clear_all_send(42, 0)
    out["other_system_answer"] = recv(["MISSION_ACK"], 1.0) is not None
    out["count_after_other_system"] = count()

    m.mav.mission_count_send(1, 1, 3, FENCE)
    fence = recv(["MISSION_ACK"])
    m.mav.mission_clear_all_send(1, 1, RALLY)
    rally = recv(["MISSION_ACK"])
    m.mav.mission_count_send(1, 1, 0, FENCE)
    fence_empty = recv(["MISSION_ACK"])
    out["fence_rally"] = [[x.type, x.mission_type] if x else None for x in (fence, rally, fence_empty)]
    out["count_after_fence_rally"] = count()

    out["land_ack"] = upload([(rel, L.MAV_CMD_NAV_LAND, 0, 47.0, 8.0)], legacy=False)
    out["off_earth_ack"] = upload([(L.MAV_FRAME_GLOBAL, L.MAV_CMD_NAV_WAYPOINT, 0, 95.0, 8.0)], legacy=False)
    out["body_frame_ack"] = upload([(L.MAV_FRAME_BODY_FRD, L.MAV_CMD_NAV_WAYPOINT, 0, 1.0, 1.0)], legacy=False)
    out["count_after_refusals"] = count()

    def param_set(name, value):
        m.mav.param_set_send(1, 1, name.encode(), value, L.MAV_PARAM_TYPE_REAL32)
        v = recv(["PARAM_VALUE"])
        return [v.param_id, v.param_value] if v else None

    # Bad parameters while disarmed: the value in force comes back, and the reason in words.
    out["param_nan"] = param_set("K1", float("nan"))
    m.mav.param_set_send(1, 1, b"NOPE", 1.0, L.MAV_PARAM_TYPE_REAL32)
    recv(["NOTHING"], 0.5)

    m.mav.mission_set_current_send(1, 1, 9)
    cur = recv(["MISSION_CURRENT"])
    out["set_current_past_end"] = cur.seq if cur else None
    m.mav.command_long_send(1, 1, L.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 3, 0, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["do_set_current"] = [ack.command, ack.result] if ack else None
    m.mav.command_long_send(1, 1, L.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["mission_start"] = [ack.command, ack.result] if ack else None
    # Modes with ArduPilot Rover's numbers: MISSION_START selected AUTO (10); STEERING (3) is
    # not ours; HOLD (4) is.
    hb = recv(["HEARTBEAT"], 1.5)
    out["after_start"] = [hb.autopilot, hb.custom_mode] if hb else None
    flag = L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    m.mav.command_long_send(1, 1, L.MAV_CMD_DO_SET_MODE, 0, flag, 3, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["steering"] = ack.result if ack else None
    m.mav.set_mode_send(1, flag, 4)  # the legacy SET_MODE message, as MAVProxy sends it
    time.sleep(0.3)
    hb = recv(["HEARTBEAT"], 1.5)
    out["after_hold"] = hb.custom_mode if hb else None

    # What a map and a status panel need.
    seen = {}
    end = time.monotonic() + 6.0
    while time.monotonic() < end and len(seen) < 6:
        msg = recv(["GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "SYS_STATUS",
                    "EXTENDED_SYS_STATE", "NAV_CONTROLLER_OUTPUT"], 1.0)
        if msg is not None:
            seen[msg.get_type()] = msg
    g, h, s = seen.get("GLOBAL_POSITION_INT"), seen.get("HOME_POSITION"), seen.get("SYS_STATUS")
    out["global"] = [g.lat, g.lon, g.hdg] if g else None
    out["home"] = [h.latitude, h.longitude] if h else None
    out["sys_status"] = [s.onboard_control_sensors_present, s.voltage_battery, s.battery_remaining] if s else None
    out["landed"] = seen["EXTENDED_SYS_STATE"].landed_state if "EXTENDED_SYS_STATE" in seen else None
    out["origin"] = "GPS_GLOBAL_ORIGIN" in seen
    out["nav"] = "NAV_CONTROLLER_OUTPUT" in seen
    m.mav.command_long_send(1, 1, L.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    v = recv(["AUTOPILOT_VERSION"])
    out["capabilities"] = v.capabilities if v else None
    ack = recv(["COMMAND_ACK"])
    out["request_message"] = ack.result if ack else None
    # GLOBAL_POSITION_INT at 5 Hz, counted over 2 s.
    m.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 200000, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["set_interval"] = ack.result if ack else None
    n, end = 0, time.monotonic() + 2.0
    while time.monotonic() < end:
        n += recv(["GLOBAL_POSITION_INT"], 0.3) is not None
    out["global_in_2s_at_5hz"] = n
    m.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 77, 1000, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["set_interval_unknown"] = ack.result if ack else None
    # An interval no Duration holds (3.4e38 µs: one datagram used to kill the link) is
    # denied, and the link still answers.
    m.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 3.4e38, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["set_interval_huge"] = ack.result if ack else None
    # ARM_DISARM knows only 0 and 1 (ArduPilot answers others UNSUPPORTED); nothing changes.
    out["arm_odd"] = []
    for odd in (2.0, -1.0, float("nan")):
        m.mav.command_long_send(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, odd, 0, 0, 0, 0, 0, 0)
        ack = recv(["COMMAND_ACK"])
        out["arm_odd"].append(ack.result if ack else None)
    m.mav.command_long_send(1, 1, L.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    out["alive_after"] = recv(["AUTOPILOT_VERSION"]) is not None
    # The superseded requests MAVProxy (GET_HOME_POSITION, every few seconds) and QGC
    # (REQUEST_PROTOCOL_VERSION) still send: the message, and ACCEPTED.
    m.mav.command_long_send(1, 1, L.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
    h = recv(["HOME_POSITION"])
    ack = recv(["COMMAND_ACK"])
    out["get_home"] = [ack.command, ack.result, h.latitude if h else None] if ack else None
    # pymavlink 2.4.50's common dialect lacks PROTOCOL_VERSION (id 300): its unknown message
    # holds the whole packet; the payload (after the 10-byte MAVLink 2 header, trailing zeros
    # cut) starts with version, min_version and max_version as little-endian u16.
    m.mav.command_long_send(1, 1, L.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0)
    v = recv(["UNKNOWN_300"])
    ack = recv(["COMMAND_ACK"])
    packet = bytes(v.data) if v else b""
    payload = packet[10:10 + packet[1]].ljust(6, b"\0") if v else b""
    versions = list(struct.unpack("<3H", payload[:6])) if v else None
    out["protocol_version"] = [ack.command, ack.result, versions] if ack else None
    # Command ids the dialect does not know (COMMAND_LONG, then COMMAND_INT): UNSUPPORTED,
    # with their own id; one for another system is not ours to answer.
    unknown = []
    for cmd in (1, 7, 12, 55555, 60000, 65000):
        m.mav.command_long_send(1, 1, cmd, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = recv(["COMMAND_ACK"])
        unknown.append([ack.command, ack.result] if ack else None)
    m.mav.command_int_send(1, 1, 0, 60001, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    unknown.append([ack.command, ack.result] if ack else None)
    out["unknown_commands"] = unknown
    m.mav.command_long_send(42, 1, 55555, 0, 0, 0, 0, 0, 0, 0, 0)
    out["unknown_other_system"] = recv(["COMMAND_ACK"], 1.0) is not None
    # The datagram that once killed the link (SET_MESSAGE_INTERVAL of 3.4e38 µs), replayed.
    m.write(bytes.fromhex("fd20000000ffbe4c0000000000429ec97f7f0000000000000000000000000000"
                          "000000000000ff0101014e02"))
    ack = recv(["COMMAND_ACK"])
    out["replayed"] = [ack.command, ack.result] if ack else None
    # Armed in HOLD: it holds (and the transition is said). MISSION_START drives the mission
    # east; 4 s later RTL brings it back to home.
    m.mav.command_long_send(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    recv(["COMMAND_ACK"])
    m.mav.command_long_send(1, 1, L.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    recv(["COMMAND_ACK"])
    time.sleep(1.0)
    # Tracking: a limit may not change, a gain not by more than ×2; both refused, it drives on.
    out["param_torque_tracking"] = param_set("MAX_TORQUE", 20.0)
    out["param_k1_tracking"] = param_set("K1", 40.0)
    # A RALLY (then FENCE) clear while tracking: refused for its type, and the mission drives on.
    m.mav.mission_clear_all_send(1, 1, RALLY)
    ack = recv(["MISSION_ACK"])
    out["rally_clear_tracking"] = [ack.type, ack.mission_type] if ack else None
    m.mav.command_long_send(1, 1, L.MAV_CMD_REQUEST_MESSAGE, 0, 32, 0, 0, 0, 0, 0, 0)
    before = recv(["LOCAL_POSITION_NED"], 1.0)
    time.sleep(0.5)
    pos, end = None, time.monotonic() + 3.0
    while time.monotonic() < end:  # reading as we wait: nothing stale is left queued
        pos = recv(["LOCAL_POSITION_NED"], 0.5) or pos
    out["away"] = [pos.x, pos.y] if pos else None
    out["moved_after_rally_clear"] = (
        ((pos.x - before.x) ** 2 + (pos.y - before.y) ** 2) ** 0.5 if pos and before else None)
    m.mav.command_long_send(1, 1, L.MAV_CMD_DO_SET_MODE, 0, flag, 11, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"])
    out["rtl"] = ack.result if ack else None
    hb, end = None, time.monotonic() + 1.5
    while time.monotonic() < end:
        hb = recv(["HEARTBEAT"], 0.5) or hb
    out["rtl_mode"] = hb.custom_mode if hb else None
    end, home = time.monotonic() + 30.0, None
    while time.monotonic() < end:
        pos = recv(["LOCAL_POSITION_NED"], 0.5)
        if pos is not None:
            home = (pos.x ** 2 + pos.y ** 2) ** 0.5
            if home < 0.05 and abs(pos.vx) + abs(pos.vy) < 0.01:
                break
    out["rtl_home_distance"] = home
    m.mav.command_long_send(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    recv(["COMMAND_ACK"])
    recv(["HEARTBEAT"], 1.5)
    out["texts"] = [t for _, t in texts]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
