"""A rover written with pymavlink (an independent MAVLink implementation) for the gateway's
MAVLink back end to drive: HEARTBEAT as GROUND_ROVER, ODOMETRY at 100 Hz, COMMAND_ACK for
MAV_CMD_COMPONENT_ARM_DISARM, SET_ACTUATOR_CONTROL_TARGET torques (controls[0] right,
controls[1] left, x max torque) applied to the plant of eq. (1) integrated here at 1 kHz.
Optionally signs and accepts only signed messages. Prints a JSON summary on exit.

usage: rover.py --link udpin:127.0.0.1:PORT --seconds S [--key HEX]
"""

import argparse
import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

# The rover of configs/mavlink.toml (RoverSettings::shipped of the Rust sim rover).
MASS, INERTIA, WHEEL_R, HALF_BASE = 15.0, 0.6, 0.127, 0.25
TAU_D = (5.0, 5.0)
MAX_TORQUE = 15.0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--key")
    a = p.parse_args()

    m = mavutil.mavlink_connection(a.link, source_system=1, source_component=1, dialect="common")
    if a.key:
        m.setup_signing(bytes.fromhex(a.key), sign_outgoing=True, allow_unsigned_callback=None, link_id=0)

    x = y = th = v = w = 0.0
    armed = False
    torques = (0.0, 0.0)
    last_setpoint = 0.0
    n_setpoints = n_signed = n_acks = 0
    start = now = time.monotonic()
    next_odo = next_hb = last_step = start
    have_peer = False
    while now - start < a.seconds:
        while True:
            msg = m.recv_match(blocking=False)
            if msg is None:
                break
            have_peer = True
            t = msg.get_type()
            if msg.get_signed():
                n_signed += 1
            if t == "SET_ACTUATOR_CONTROL_TARGET":
                torques = (msg.controls[0] * MAX_TORQUE, msg.controls[1] * MAX_TORQUE)
                last_setpoint = time.monotonic()
                n_setpoints += 1
            elif t == "COMMAND_LONG" and msg.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                armed = msg.param1 == 1.0
                m.mav.command_ack_send(msg.command, mavutil.mavlink.MAV_RESULT_ACCEPTED)
                n_acks += 1
        # Eq. (1), semi-implicit Euler in steps of at most 1 ms over the real time elapsed;
        # zero torque without fresh setpoints, brakes while disarmed.
        t_now = time.monotonic()
        elapsed, last_step = t_now - last_step, t_now
        steps = max(1, math.ceil(elapsed / 0.001))
        dt = elapsed / steps
        tr, tl = torques if armed and t_now - last_setpoint < 0.5 else (0.0, 0.0)
        tau1, tau2 = tr + tl, tr - tl
        for _ in range(steps):
            if armed:
                v += dt * (tau1 / (WHEEL_R * MASS) + math.cos(th) / MASS * TAU_D[0])
                w += dt * (HALF_BASE / (WHEEL_R * INERTIA) * tau2 + TAU_D[1] / INERTIA)
            else:
                v *= math.exp(-dt / 0.2)
                w *= math.exp(-dt / 0.2)
            x += dt * v * math.cos(th)
            y += dt * v * math.sin(th)
            th += dt * w
        now = time.monotonic()
        if have_peer and now >= next_hb:
            next_hb = now + 1.0
            base = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GROUND_ROVER,
                                 mavutil.mavlink.MAV_AUTOPILOT_GENERIC, base, 0, 0)
        if have_peer and now >= next_odo:
            next_odo += 0.01
            # ENU/FLU → NED/FRD: north = y, east = x, yaw = pi/2 - theta, yaw rate = -w.
            yaw = math.pi / 2 - th
            q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            nan = [float("nan")] * 21
            m.mav.odometry_send(int((now - start) * 1e6), mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                mavutil.mavlink.MAV_FRAME_BODY_FRD, y, x, 0.0, q, v, 0.0, 0.0,
                                0.0, 0.0, -w, nan, nan)
        if not have_peer:
            # Announce ourselves until the gateway's first message (udpin has no peer yet).
            time.sleep(0.01)
        time.sleep(0.0005)
    sig = m.mav.signing
    print(json.dumps({
        "setpoints": n_setpoints, "signed": n_signed, "acks": n_acks, "armed": armed,
        "badsig": sig.badsig_count, "goodsig": sig.goodsig_count,
        "pose": [x, y, th], "v": v,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
