"""A differential-drive rover in MuJoCo (PyPI `mujoco`, physics nobody here wrote), driven
by the gateway's MAVLink back end like an actuator vehicle: it sends HEARTBEAT as
GROUND_ROVER and ODOMETRY at --odom-hz with sensor noise, answers ARM_DISARM, and applies
SET_ACTUATOR_CONTROL_TARGET torques (controls[0] right, controls[1] left, x --max-torque)
to two wheel motors with first-order current lag. The chassis has the given mass and yaw
inertia; the wheels are cylinders on hinge joints with Coulomb (frictionloss) and viscous
(damping) friction, rolling on the ground by contact friction; two low-friction spheres are
the casters. Optional: a friction step, a low-friction patch, a start offset. The world is
stepped in real time at 1 kHz. Prints a JSON summary on exit.

usage: mujoco_rover.py --link udpin:127.0.0.1:PORT --seconds S [vehicle and scenario options]
"""

import argparse
import json
import math
import os
import sys
import time

import mujoco
import numpy as np

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


def model_xml(a) -> str:
    r, half, wheel_w = a.wheel_radius, a.half_base, 0.04
    caster_r = 0.03
    # Chassis box: its inertia comes from <inertial>, so the yaw inertia is exactly --inertia.
    # A contact takes the friction of its higher-priority geom: the casters and the patch
    # keep their own (MuJoCo otherwise takes the larger of the two).
    ixx = iyy = max(a.inertia * 0.6, 1e-3)
    patch = ""
    if a.patch:
        x0, x1, y0, y1, mu = a.patch
        patch = (f'<geom name="patch" type="box" pos="{(x0 + x1) / 2} {(y0 + y1) / 2} -0.0005" '
                 f'size="{(x1 - x0) / 2} {(y1 - y0) / 2} 0.0005" friction="{mu} 0.005 0.0001" priority="2"/>')
    return f"""
<mujoco model="rover">
  <option timestep="0.001" integrator="implicitfast"/>
  <worldbody>
    <geom name="ground" type="plane" size="50 50 0.1" friction="{a.ground_friction} 0.005 0.0001"/>
    {patch}
    <body name="chassis" pos="{a.x} {a.y} {r}" euler="0 0 {a.theta}">
      <freejoint/>
      <inertial pos="0 0 0" mass="{a.mass}" diaginertia="{ixx} {iyy} {a.inertia}"/>
      <geom type="box" size="0.2 {half - wheel_w} 0.05" pos="0 0 0.05" mass="0" contype="0" conaffinity="0"/>
      <geom name="caster_front" type="sphere" size="{caster_r}" pos="0.25 0 {caster_r - r}" mass="0"
            friction="0.01 0.001 0.0001" priority="1"/>
      <geom name="caster_back" type="sphere" size="{caster_r}" pos="-0.25 0 {caster_r - r}" mass="0"
            friction="0.01 0.001 0.0001" priority="1"/>
      <body name="wheel_right" pos="0 {-half} 0">
        <joint name="right" type="hinge" axis="0 1 0" damping="{a.viscous}" frictionloss="{a.coulomb}" armature="0.002"/>
        <geom type="cylinder" size="{r} {wheel_w / 2}" euler="90 0 0" mass="{a.wheel_mass}" friction="{a.ground_friction} 0.005 0.0001"/>
      </body>
      <body name="wheel_left" pos="0 {half} 0">
        <joint name="left" type="hinge" axis="0 1 0" damping="{a.viscous}" frictionloss="{a.coulomb}" armature="0.002"/>
        <geom type="cylinder" size="{r} {wheel_w / 2}" euler="90 0 0" mass="{a.wheel_mass}" friction="{a.ground_friction} 0.005 0.0001"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="motor_right" joint="right" dyntype="filter" dynprm="{max(a.motor_lag, 1e-4)}"
             gainprm="1" ctrllimited="true" ctrlrange="{-a.max_torque} {a.max_torque}"/>
    <general name="motor_left" joint="left" dyntype="filter" dynprm="{max(a.motor_lag, 1e-4)}"
             gainprm="1" ctrllimited="true" ctrlrange="{-a.max_torque} {a.max_torque}"/>
  </actuator>
</mujoco>
"""


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--mass", type=float, default=16.0)
    p.add_argument("--inertia", type=float, default=0.7, help="chassis yaw inertia, kg m^2")
    p.add_argument("--wheel-radius", type=float, default=0.127)
    p.add_argument("--half-base", type=float, default=0.25)
    p.add_argument("--wheel-mass", type=float, default=0.3)
    p.add_argument("--max-torque", type=float, default=8.0, help="per-wheel motor limit, N m")
    p.add_argument("--motor-lag", type=float, default=0.003, help="current-loop time constant, s")
    p.add_argument("--coulomb", type=float, default=0.3, help="wheel Coulomb friction, N m")
    p.add_argument("--viscous", type=float, default=0.1, help="wheel viscous friction, N m s")
    p.add_argument("--ground-friction", type=float, default=0.8)
    p.add_argument("--odom-hz", type=float, default=100.0)
    p.add_argument("--noise", type=float, default=1.0, help="scale of the sensor noise")
    p.add_argument("--friction-step", type=float, nargs=2, metavar=("T", "FACTOR"),
                   help="wheel friction times FACTOR, T s after the first arm")
    p.add_argument("--patch", type=float, nargs=5, metavar=("X0", "X1", "Y0", "Y1", "MU"))
    p.add_argument("--x", type=float, default=0.0)
    p.add_argument("--y", type=float, default=0.0)
    p.add_argument("--theta", type=float, default=0.0, help="start heading, deg")
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()

    model = mujoco.MjModel.from_xml_string(model_xml(a))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    chassis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    rng = np.random.default_rng(a.seed)
    vel = np.zeros(6)

    m = mavutil.mavlink_connection(a.link, source_system=1, source_component=1, dialect="common")
    armed = False
    torques = (0.0, 0.0)
    last_setpoint = -1.0
    n_setpoints = n_odometry = 0
    stepped = False
    armed_at = None
    sat = 0
    max_yaw_rate = 0.0
    start = time.monotonic()
    sim_t = 0.0
    next_odo = next_hb = 0.0
    have_peer = False
    while time.monotonic() - start < a.seconds:
        while True:
            msg = m.recv_match(blocking=False)
            if msg is None:
                break
            have_peer = True
            t = msg.get_type()
            if t == "SET_ACTUATOR_CONTROL_TARGET":
                torques = (msg.controls[0] * a.max_torque, msg.controls[1] * a.max_torque)
                last_setpoint = sim_t
                n_setpoints += 1
                sat += int(max(abs(c) for c in msg.controls[:2]) >= 0.999)
            elif t == "COMMAND_LONG" and msg.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                armed = msg.param1 == 1.0
                m.mav.command_ack_send(msg.command, mavutil.mavlink.MAV_RESULT_ACCEPTED)
        # Real time: step the world up to now, at its own 1 ms.
        wall = time.monotonic() - start
        while sim_t + model.opt.timestep <= wall:
            live = armed and sim_t - last_setpoint < 0.5
            data.ctrl[:] = torques if live else (0.0, 0.0)
            if armed and armed_at is None:
                armed_at = sim_t
            if (a.friction_step and not stepped and armed_at is not None
                    and sim_t - armed_at >= a.friction_step[0]):
                model.dof_frictionloss[6:8] *= a.friction_step[1]
                model.dof_damping[6:8] *= a.friction_step[1]
                stepped = True
            mujoco.mj_step(model, data)
            sim_t += model.opt.timestep
            if have_peer and sim_t >= next_odo:
                next_odo += 1.0 / a.odom_hz
                mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, chassis, vel, 0)
                w_, x_, y_, z_ = data.xquat[chassis]
                th = math.atan2(2 * (w_ * z_ + x_ * y_), 1 - 2 * (y_ * y_ + z_ * z_))
                v = vel[3] * math.cos(th) + vel[4] * math.sin(th)
                w = vel[2]
                max_yaw_rate = max(max_yaw_rate, abs(w))
                n = a.noise
                px, py = data.xpos[chassis][:2] + rng.normal(0.0, 0.002 * n, 2)
                th += rng.normal(0.0, 0.002 * n)
                v += rng.normal(0.0, 0.005 * n)
                w += rng.normal(0.0, 0.005 * n)
                # ENU/FLU → NED/FRD: north = y, east = x, yaw = pi/2 - theta, yaw rate = -w.
                yaw = math.pi / 2 - th
                q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
                nan = [float("nan")] * 21
                m.mav.odometry_send(int(sim_t * 1e6), mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                    mavutil.mavlink.MAV_FRAME_BODY_FRD, py, px, 0.0, q, v, 0.0,
                                    0.0, 0.0, 0.0, -w, nan, nan)
                n_odometry += 1
        if have_peer and wall >= next_hb:
            next_hb = wall + 1.0
            base = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GROUND_ROVER,
                                 mavutil.mavlink.MAV_AUTOPILOT_GENERIC, base, 0, 0)
        if not have_peer:
            time.sleep(0.01)
        time.sleep(0.0005)
    x, y = data.xpos[chassis][:2]
    print(json.dumps({
        "setpoints": n_setpoints, "odometry": n_odometry, "armed": armed,
        "saturated_share": sat / max(n_setpoints, 1), "max_yaw_rate": max_yaw_rate,
        "pose": [float(x), float(y)], "sim_s": sim_t,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
