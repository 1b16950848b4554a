"""The largest inputs a Zenoh or ROS 2 client can send, sent as those clients would
(eclipse-zenoh; the ROS 2 Path as rmw_zenoh publishes it, `ros2_peer.Publisher`). Used by
gateway/tests/zenoh_interop.rs:

    python burst_peer.py ENDPOINT ROBOT_ID BODY_LIMIT ROUNDS [ANSWERS]

Each round puts a payload of BODY_LIMIT bytes on `reference`, `cmd` and `teleop`, and a CDR
`nav_msgs/Path` of BODY_LIMIT bytes that declares more poses than it holds, then one of
16 MiB on `reference` and on the Path topic. Each put of the largest size the gateway
takes is answered on `ugv/<id>/errors`. Last, a `heartbeat` on `cmd`, to show the link still
takes commands, once ANSWERS errors came (default: all, 4 a round) or 30 s passed. Prints one
JSON object: the errors answered, and the heartbeat's ack.
"""

import json
import struct
import sys
import time

import zenoh

from client import open_client
from ros2_peer import Publisher

HUGE = 16 << 20


def wait_for(items, n, seconds):
    deadline = time.time() + seconds
    while len(items) < n and time.time() < deadline:
        time.sleep(0.02)


def main():
    endpoint, robot, body_limit, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    answers = int(sys.argv[5]) if len(sys.argv) > 5 else 4 * rounds
    session = open_client(endpoint)
    errors, acks = [], []
    session.declare_subscriber(f"ugv/{robot}/errors", lambda s: errors.append(json.loads(s.payload.to_bytes())))
    session.declare_subscriber(f"ugv/{robot}/ack", lambda s: acks.append(json.loads(s.payload.to_bytes())))
    plan = Publisher(session, f"/{robot}/plan", "nav_msgs/msg/Path")
    time.sleep(1.0)  # let the subscriptions and the publisher's token propagate

    # A Path: CDR header, header stamp, frame "map", then a pose count no payload could hold.
    path_head = b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0) + struct.pack("<I", 4) + b"map\x00"
    path = lambda size: path_head + struct.pack("<I", 0xFFFF_FFFF) + bytes(size - len(path_head) - 4)
    block = {"congestion_control": zenoh.CongestionControl.BLOCK}  # none lost on our side
    for _ in range(rounds):
        for key in ("reference", "cmd", "teleop"):
            session.put(f"ugv/{robot}/{key}", b"x" * body_limit, **block)
        plan.put(None, raw=path(body_limit), **block)
        session.put(f"ugv/{robot}/reference", b"x" * HUGE, **block)
        plan.put(None, raw=path(HUGE), **block)
    wait_for(errors, answers, 30)
    before = len(acks)
    session.put(f"ugv/{robot}/cmd", "heartbeat", **block)
    wait_for(acks, before + 1, 10)
    print(json.dumps({"errors": errors, "heartbeat": acks[-1] if acks else None}))
    session.close()


if __name__ == "__main__":
    main()
