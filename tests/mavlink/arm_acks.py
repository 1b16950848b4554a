"""A pymavlink ground station arms the gateway and records every COMMAND_ACK for the arm,
IN_PROGRESS included, until a final one; prints a JSON summary on its last line.

usage: arm_acks.py --link udpout:127.0.0.1:PORT
"""

import argparse
import json
import os
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    a = p.parse_args()
    m = mavutil.mavlink_connection(a.link, source_system=255, source_component=190, dialect="common")
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    if m.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is None:
        raise SystemExit("no heartbeat from the gateway")
    asked = time.monotonic()
    m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    acks, texts, final_s = [], [], None
    while time.monotonic() - asked < 12 and final_s is None:
        msg = m.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            acks.append(msg.result)
            if msg.result != mavutil.mavlink.MAV_RESULT_IN_PROGRESS:
                final_s = time.monotonic() - asked
    print(json.dumps({"acks": acks, "final_s": final_s, "texts": texts}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
