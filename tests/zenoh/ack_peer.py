"""A script commanding one gateway over Zenoh and reading the answers, as a fleet tool
would (eclipse-zenoh, the Python client). Used by gateway/tests/zenoh_interop.rs:

    python ack_peer.py ENDPOINT ROBOT_ID

It joins as a client of ENDPOINT only (multicast scouting off), subscribes to
`ugv/<id>/ack` and `telemetry`, puts a reference, a queued one, a malformed one and five
commands, the last of a megabyte (each tagged with an attachment but one), waits for each
answer in turn,
and prints one JSON object: the answers in order, and one telemetry payload.
"""

import json
import sys
import time

from client import open_client

LINE = {"kind": "primitive", "shape": "line", "speed_mps": 0.3, "duration_s": 30}
PUTS = [
    ("reference", json.dumps(LINE), "ref-1"),
    ("reference/queue", json.dumps(LINE), "queue-1"),
    ("reference", '{"kind": "waypoints", "points": [', "bad-ref"),
    ("cmd", "arm", "cmd-arm"),
    ("cmd", "fly", "cmd-fly"),
    ("cmd", json.dumps({"cmd": "estop"}), "cmd-estop"),
    ("cmd", "arm", None),
    ("cmd", "x" * 1_000_000, "cmd-huge"),
    ("cmd", "heartbeat", "cmd-heartbeat"),
]


def main():
    endpoint, robot = sys.argv[1], sys.argv[2]
    session = open_client(endpoint)
    acks, telemetry = [], []
    session.declare_subscriber(f"ugv/{robot}/ack", lambda s: acks.append(json.loads(s.payload.to_bytes())))
    session.declare_subscriber(f"ugv/{robot}/telemetry", lambda s: telemetry.append(json.loads(s.payload.to_bytes())))
    time.sleep(1.0)  # let the subscriptions propagate
    for key, payload, tag in PUTS:
        before = len(acks)
        if tag is None:
            session.put(f"ugv/{robot}/{key}", payload)
        else:
            session.put(f"ugv/{robot}/{key}", payload, attachment=tag)
        deadline = time.time() + 10
        while len(acks) == before and time.time() < deadline:
            time.sleep(0.02)
    print(json.dumps({"acks": acks, "telemetry": telemetry[-1:]}))
    session.close()


if __name__ == "__main__":
    main()
