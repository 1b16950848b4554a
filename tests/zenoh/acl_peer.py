"""Three peers of a gateway run on configs/zenoh-acl.json5, over its TLS link: one without
credentials, a `dashboard` user and an `operator`. Used by gateway/tests/zenoh_interop.rs:

    python acl_peer.py ENDPOINT CA_PEM ROBOT_ID

Each joins, counts the robot's telemetry for 1 s, puts `arm` on its `cmd` key, submits a
trajectory as a query on `submit`, publishes a nav_msgs/Path on the ROS 2 `plan` topic (as
`ros2 topic pub` on rmw_zenoh would, the key and CDR from rosbags), and reports the mode and
trajectory id the telemetry shows after each. Prints one JSON object keyed by peer."""

import json
import sys
import time

import struct

import zenoh
from rosbags.typesys import Stores, get_typestore

endpoint, ca, robot = sys.argv[1:4]


def visit(credentials):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
    if credentials:
        conf.insert_json5("transport/auth/usrpwd", json.dumps(credentials))
    session = zenoh.open(conf)
    seen = {"count": 0, "mode": None, "trajectory_id": None}

    def on_telemetry(sample):
        seen["count"] += 1
        t = json.loads(sample.payload.to_bytes())
        seen["mode"], seen["trajectory_id"] = t["mode"], t["trajectory_id"]

    session.declare_subscriber(f"ugv/{robot}/telemetry", on_telemetry)
    time.sleep(1.0)
    count, before = seen["count"], seen["mode"]
    session.put(f"ugv/{robot}/cmd", "arm")
    time.sleep(1.0)
    mode_after = seen["mode"]
    line = {"kind": "primitive", "shape": "line", "speed_mps": 0.3, "duration_s": 30}
    replies = list(session.get(f"ugv/{robot}/submit", payload=json.dumps(line), timeout=2.0))
    submitted = [json.loads(r.ok.payload.to_bytes())["id"] for r in replies if r.ok is not None]
    time.sleep(0.3)
    after_submit = seen["trajectory_id"]
    session.put(ros_plan_key(), ros_plan(), attachment=struct.pack("<qqB", 1, time.time_ns(), 16) + bytes(16))
    time.sleep(1.0)
    session.close()
    return {"telemetry": count, "mode_before": before, "mode_after": mode_after, "submitted": submitted,
            "trajectory_after_submit": after_submit, "trajectory_after_plan": seen["trajectory_id"]}


TYPES = get_typestore(Stores.ROS2_JAZZY)


def ros_plan_key():
    return f"0/{robot}/plan/nav_msgs::msg::dds_::Path_/{TYPES.hash_rihs01('nav_msgs/msg/Path')}"


def ros_plan():
    t = TYPES.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="odom")
    poses = [t["geometry_msgs/msg/PoseStamped"](header=header, pose=t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        for x, y in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]]
    return bytes(TYPES.serialize_cdr(t["nav_msgs/msg/Path"](header=header, poses=poses), "nav_msgs/msg/Path"))


print(json.dumps({
    "anonymous": visit(None),
    "dashboard": visit({"user": "dashboard", "password": "dashboard-test-secret"}),
    "operator": visit({"user": "operator", "password": "operator-test-secret"}),
}))
