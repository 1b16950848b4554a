"""A dashboard and an operator on Zenoh, as a real third-party peer of the gateway
(eclipse-zenoh, the Python client). Used by gateway/tests/zenoh_interop.rs:

    python peer.py ENDPOINT [ENDPOINT ...]

It joins the gateways' network (peer mode, multicast scouting off), then prints one JSON
object with what it saw: telemetry counts per robot over 2 s, the answer to a malformed
reference, rover1 tracking a reference it published, rover2 driven by teleop and brought
to rest by the deadline, the `state`/`config` queryables and the liveliness tokens.
"""

import json
import sys
import time

import zenoh


def main():
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(sys.argv[1:]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    seen = {"telemetry": {}, "latest": {}, "errors": [], "status": []}

    def on_telemetry(sample):
        robot = str(sample.key_expr).split("/")[1]
        seen["telemetry"][robot] = seen["telemetry"].get(robot, 0) + 1
        seen["latest"][robot] = json.loads(sample.payload.to_bytes())

    session.declare_subscriber("ugv/*/telemetry", on_telemetry)
    session.declare_subscriber("ugv/rover1/errors", lambda s: seen["errors"].append(json.loads(s.payload.to_bytes())))
    session.declare_subscriber("ugv/rover1/status", lambda s: seen["status"].append(json.loads(s.payload.to_bytes())))
    time.sleep(0.5)  # let the subscriptions propagate
    seen["telemetry"] = {}
    time.sleep(2.0)
    counts = dict(seen["telemetry"])

    session.put("ugv/rover1/reference", '{"kind": "waypoints", "points": [')
    session.put("ugv/rover1/reference", '{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}]}')
    session.put("ugv/rover1/reference", '{"kind": "waypoints", "points": [{"x_m": "NaN", "y_m": 0}]}')
    session.put("ugv/rover1/reference", '{"kind": "waypoints", "points": [], "speed": 3}')
    session.put("ugv/rover1/reference", '{"kind": "waypoints", "points": [' + '{"x_m": 1, "y_m": 1},' * 70000 + ']}')
    session.put("ugv/rover1/cmd", "launch")
    session.put("ugv/rover1/cmd", "arm")
    time.sleep(0.3)
    session.put("ugv/rover1/reference", json.dumps(
        {"kind": "primitive", "shape": "circle", "radius_m": 1.0, "duration_s": 30}))
    time.sleep(1.5)
    rover1 = seen["latest"]["rover1"]

    session.put("ugv/rover2/cmd", json.dumps({"cmd": "arm"}))
    time.sleep(0.3)
    for _ in range(30):
        session.put("ugv/rover2/teleop", json.dumps({"v_mps": 0.5, "omega_radps": 0.0}))
        time.sleep(0.05)
    teleop_mode = seen["latest"]["rover2"]["mode"]
    teleop_vr = seen["latest"]["rover2"]["vr_mps"]
    time.sleep(2.5)  # deadline 0.5 s, then 1 s of braking from 0.5 m/s
    stopped = seen["latest"]["rover2"]

    state = [json.loads(r.ok.payload.to_bytes()) for r in session.get("ugv/rover1/state") if r.ok]
    config = [json.loads(r.ok.payload.to_bytes()) for r in session.get("ugv/rover2/config") if r.ok]
    alive = sorted(str(r.ok.key_expr) for r in session.liveliness().get("ugv/*/alive") if r.ok)
    print(json.dumps({
        "counts": counts,
        "errors": seen["errors"],
        "status": seen["status"],
        "rover1": {"mode": rover1["mode"], "trajectory_id": rover1["trajectory_id"]},
        "teleop": {"mode": teleop_mode, "vr_mps": teleop_vr},
        "stopped": {"mode": stopped["mode"], "vr_mps": stopped["vr_mps"], "v_mps": stopped["v_mps"]},
        "state": state,
        "config": config,
        "alive": alive,
    }))
    session.close()


if __name__ == "__main__":
    main()
