"""Three peers of a gateway run on configs/zenoh-acl.json5, over its TLS link: one without
credentials, a `dashboard` user and an `operator`. Used by gateway/tests/zenoh_interop.rs:

    python acl_peer.py ENDPOINT CA_PEM ROBOT_ID

Each joins, counts the robot's telemetry for 1 s, puts `arm` on its `cmd` key, and reports
the mode the telemetry shows 1 s later. Prints one JSON object keyed by peer."""

import json
import sys
import time

import zenoh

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
    seen = {"count": 0, "mode": None}

    def on_telemetry(sample):
        seen["count"] += 1
        seen["mode"] = json.loads(sample.payload.to_bytes())["mode"]

    session.declare_subscriber(f"ugv/{robot}/telemetry", on_telemetry)
    time.sleep(1.0)
    count, before = seen["count"], seen["mode"]
    session.put(f"ugv/{robot}/cmd", "arm")
    time.sleep(1.0)
    session.close()
    return {"telemetry": count, "mode_before": before, "mode_after": seen["mode"]}


print(json.dumps({
    "anonymous": visit(None),
    "dashboard": visit({"user": "dashboard", "password": "dashboard-test-secret"}),
    "operator": visit({"user": "operator", "password": "operator-test-secret"}),
}))
