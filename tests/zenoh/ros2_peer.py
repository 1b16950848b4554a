"""`ros2 topic list / echo / pub` against the gateway's rmw_zenoh node, done the way rmw_zenoh
does them, by a peer that shares no code with the gateway: eclipse-zenoh for the session,
rosbags (Jazzy) for the message definitions, CDR and RIHS01 type hashes, xxhash for the
GIDs. Used by gateway/tests/ros2_interop.rs.

    python ros2_peer.py ZENOH_ENDPOINT HTTP_BASE_URL

Prints one JSON object with what it found; the Rust test asserts on it.
"""

import json
import struct
import sys
import time
import urllib.request

import xxhash
from client import open_client
from rosbags.typesys import Stores, get_typestore

TYPES = get_typestore(Stores.ROS2_JAZZY)
DOMAIN = 0


def http(base, method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method=method,
                                 headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=5) as r:
        return json.loads(r.read() or b"null")


def demangle(part):
    return part.replace("%", "/")


def ros_type(dds):
    """nav_msgs::msg::dds_::Odometry_ -> nav_msgs/msg/Odometry"""
    package, _, _, name = dds.split("::")
    return f"{package}/msg/{name[:-1]}"


def dds_type(ros):
    package, _, name = ros.split("/")
    return f"{package}::msg::dds_::{name}_"


def graph(session):
    """The ROS graph from the liveliness tokens under @ros2_lv/<domain>/, as rmw_zenoh's
    graph cache reads them."""
    nodes, endpoints = [], []
    for reply in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=2.0):
        key = str(reply.ok.key_expr)
        p = key.split("/")
        if p[5] == "NN":
            nodes.append({"namespace": demangle(p[7]), "name": p[8]})
        elif p[5] in ("MP", "MS"):
            endpoints.append({"role": p[5], "node": p[8], "topic": demangle(p[9]), "dds_type": p[10],
                              "hash": p[11], "qos": p[12], "token": key})
    return nodes, endpoints


def key(topic, ros):
    return f"{DOMAIN}/{topic.strip('/')}/{dds_type(ros)}/{TYPES.hash_rihs01(ros)}"


class Publisher:
    """A publisher as ros2cli's would be on rmw_zenoh: a token, then CDR with attachments."""

    def __init__(self, session, topic, ros):
        zid = str(session.zid())
        self.token = (f"@ros2_lv/{DOMAIN}/{zid}/0/10/MP/%/%/_ros2cli_peer/{topic.replace('/', '%')}/"
                      f"{dds_type(ros)}/{TYPES.hash_rihs01(ros)}/::,7:,:,:,,")
        self.held = session.liveliness().declare_token(self.token)
        self.gid = xxhash.xxh3_128_intdigest(self.token.encode()).to_bytes(16, "little")
        self.session, self.key, self.ros, self.seq = session, key(topic, ros), ros, 0

    def put(self, message, raw=None, **options):
        self.seq += 1
        attachment = struct.pack("<qqB", self.seq, time.time_ns(), 16) + self.gid
        payload = raw if raw is not None else bytes(TYPES.serialize_cdr(message, self.ros))
        self.session.put(self.key, payload, attachment=attachment, **options)


def main():
    endpoint, base = sys.argv[1], sys.argv[2]
    session = open_client(endpoint)
    out = {"errors": []}
    session.declare_subscriber("ugv/rover1/errors",
                               lambda s: out["errors"].append(json.loads(s.payload.to_bytes())))

    # ros2 node list / topic list -t: from the tokens.
    nodes, endpoints = graph(session)
    out["nodes"] = nodes
    out["topics"] = sorted({(e["role"], e["topic"], ros_type(e["dds_type"])) for e in endpoints})
    # Each type hash as the ROS type definitions give it.
    out["hash_mismatches"] = [e for e in endpoints if e["hash"] != TYPES.hash_rihs01(ros_type(e["dds_type"]))]

    # ros2 topic echo: the type from the publisher's token, the key from our own type support.
    samples = {"/rover1/odom": [], "/rover1/tracking": []}

    def echo(topic):
        token = next(e for e in endpoints if e["role"] == "MP" and e["topic"] == topic)
        ros = ros_type(token["dds_type"])
        gid = xxhash.xxh3_128_intdigest(token["token"].encode()).to_bytes(16, "little")

        def on_sample(s):
            a = s.attachment.to_bytes() if s.attachment is not None else b""
            seq, stamp_ns, n = struct.unpack("<qqB", a[:17]) if len(a) == 33 else (0, 0, 0)
            m = TYPES.deserialize_cdr(s.payload.to_bytes(), ros)
            samples[topic].append({"message": m, "seq": seq, "stamp_ns": stamp_ns, "received_ns": time.time_ns(),
                                   "gid_ok": a[17:] == gid and n == 16, "attachment_len": len(a),
                                   "encoding": str(s.encoding)})
        return session.declare_subscriber(key(topic, ros), on_sample)

    subs = [echo("/rover1/odom"), echo("/rover1/tracking")]
    time.sleep(1.0)
    odom = list(samples["/rover1/odom"])
    out["odom"] = {
        "count": len(odom),
        "seq_steps": sorted({b["seq"] - a["seq"] for a, b in zip(odom, odom[1:])}),
        "attachment_lens": sorted({s["attachment_len"] for s in odom}),
        "gid_ok": all(s["gid_ok"] for s in odom),
        "encodings": sorted({s["encoding"] for s in odom}),
        "max_stamp_age_s": max((s["received_ns"] - s["stamp_ns"]) / 1e9 for s in odom),
        "frames": sorted({(s["message"].header.frame_id, s["message"].child_frame_id) for s in odom}),
        "header_vs_attachment_s": max(abs(s["message"].header.stamp.sec + s["message"].header.stamp.nanosec / 1e9
                                          - s["stamp_ns"] / 1e9) for s in odom),
    }
    tracking = samples["/rover1/tracking"][-1]["message"]
    out["tracking"] = {"labels": [d.label for d in tracking.layout.dim], "len": len(tracking.data)}

    # ros2 topic pub cmd_vel while disarmed: refused, said on errors.
    Twist, Vector3 = TYPES.types["geometry_msgs/msg/Twist"], TYPES.types["geometry_msgs/msg/Vector3"]
    twist = Publisher(session, "/rover1/cmd_vel", "geometry_msgs/msg/Twist")
    time.sleep(0.3)
    move = Twist(linear=Vector3(x=0.4, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.2))
    twist.put(move)
    time.sleep(0.5)
    # A payload that is no Twist: named on errors.
    twist.put(None, raw=b"\x00\x01\x00\x00\x01")
    time.sleep(0.3)

    # Armed: ros2 topic pub -r 20 /rover1/cmd_vel geometry_msgs/msg/Twist ... for 1.5 s.
    http(base, "POST", "/v1/arm")
    for _ in range(30):
        twist.put(move)
        time.sleep(0.05)
    state = http(base, "GET", "/v1/state")
    last = samples["/rover1/odom"][-1]["message"]
    # A Twist without the attachment, and one under another type hash: neither is taken.
    time.sleep(1.0)  # the stream above ends: the deadline stops the rover
    reverse = Twist(linear=Vector3(x=-0.3, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0))
    other_hash = twist.key.rsplit("/", 1)[0] + "/RIHS01_" + "0" * 64
    for _ in range(10):
        session.put(twist.key, bytes(TYPES.serialize_cdr(reverse, "geometry_msgs/msg/Twist")))
        session.put(other_hash, bytes(TYPES.serialize_cdr(reverse, "geometry_msgs/msg/Twist")),
                    attachment=struct.pack("<qqB", 99, time.time_ns(), 16) + twist.gid)
        time.sleep(0.05)
    out["not_taken_vr_mps"] = http(base, "GET", "/v1/state")["vr_mps"]
    out["driving"] = {"mode": state["mode"], "v_mps": state["v_mps"], "vr_mps": state["vr_mps"],
                      "omegar_radps": state["omegar_radps"],
                      "odom_v": last.twist.twist.linear.x, "odom_xy": [last.pose.pose.position.x, last.pose.pose.position.y],
                      "state_xy": [state["x_m"], state["y_m"]]}
    # Publishing stopped: the teleop deadline stopped the rover.
    time.sleep(1.5)
    out["after_deadline"] = {k: http(base, "GET", "/v1/state")[k] for k in ("mode", "v_mps", "vr_mps")}

    # TwistStamped on the same topic drives too.
    TwistStamped, Header, Time = (TYPES.types[t] for t in
                                  ("geometry_msgs/msg/TwistStamped", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    stamped = Publisher(session, "/rover1/cmd_vel", "geometry_msgs/msg/TwistStamped")
    time.sleep(0.3)
    for _ in range(25):  # 1.25 s: the teleop ramp (0.5 m/s²) reaches 0.3 m/s in 0.6 s
        stamped.put(TwistStamped(header=Header(stamp=Time(sec=0, nanosec=0), frame_id="base_link"),
                                 twist=Twist(linear=Vector3(x=0.3, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0))))
        time.sleep(0.05)
    out["stamped_vr_mps"] = http(base, "GET", "/v1/state")["vr_mps"]
    time.sleep(2.0)

    # A nav_msgs/Path in the odom frame from where the rover stands: tracked as waypoints.
    Path, PoseStamped, Pose, Point, Quaternion = (TYPES.types[t] for t in (
        "nav_msgs/msg/Path", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose",
        "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion"))
    s = http(base, "GET", "/v1/state")
    x0, y0 = s["x_m"], s["y_m"]

    def path(frame, points):
        header = Header(stamp=Time(sec=0, nanosec=0), frame_id=frame)
        poses = [PoseStamped(header=header, pose=Pose(position=Point(x=x0 + dx, y=y0 + dy, z=0.0),
                                                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
                 for dx, dy in points]
        return Path(header=header, poses=poses)

    plan = Publisher(session, "/rover1/plan", "nav_msgs/msg/Path")
    time.sleep(0.3)
    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    plan.put(path("map", square))
    time.sleep(0.5)
    plan.put(path("odom", square))
    time.sleep(1.5)
    current = http(base, "GET", "/v1/trajectories/current")
    planned = http(base, "GET", f"/v1/trajectories/{current['id']}/path")
    state = http(base, "GET", "/v1/state")
    out["plan"] = {"kind": current["kind"], "mode": state["mode"], "waypoints": planned["waypoints"],
                   "start": [x0, y0], "length_m": current["length_m"], "duration_s": current["duration_s"]}
    http(base, "POST", "/v1/disarm")
    for sub in subs:
        sub.undeclare()
    time.sleep(0.2)
    print(json.dumps(out))
    session.close()


if __name__ == "__main__":
    main()
