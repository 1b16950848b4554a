"""The gateway's ROS 2 odometry as a Python rmw_zenoh-style subscriber sees it, for the
benchmark (gateway/examples/bench.rs):

    python odom_rate.py ZENOH_ENDPOINT SECONDS

Subscribes to /rover1/odom's rmw_zenoh key (the type hash from rosbags), decodes each
sample's CDR with rosbags, and prints one JSON object: samples per second, and the latency
from the attachment's source timestamp to reception (p50, p99, max, ms)."""

import json
import struct
import sys
import time

from client import open_client
from rosbags.typesys import Stores, get_typestore

TYPES = get_typestore(Stores.ROS2_JAZZY)
ODOM = "nav_msgs/msg/Odometry"


def main():
    endpoint, seconds = sys.argv[1], float(sys.argv[2])
    session = open_client(endpoint)
    latencies = []
    counting = [False]

    def on_sample(s):
        received = time.time_ns()
        TYPES.deserialize_cdr(s.payload.to_bytes(), ODOM)
        sent = struct.unpack("<qq", s.attachment.to_bytes()[:16])[1]
        if counting[0]:
            latencies.append((received - sent) / 1e6)

    session.declare_subscriber(f"0/rover1/odom/nav_msgs::msg::dds_::Odometry_/{TYPES.hash_rihs01(ODOM)}", on_sample)
    time.sleep(0.5)
    counting[0] = True
    time.sleep(seconds)
    counting[0] = False
    lat = sorted(latencies)
    pick = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] if lat else float("nan")
    print(json.dumps({"rate_hz": len(lat) / seconds, "p50_ms": pick(0.5), "p99_ms": pick(0.99),
                      "max_ms": lat[-1] if lat else float("nan")}))
    session.close()


if __name__ == "__main__":
    main()
