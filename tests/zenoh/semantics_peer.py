"""Zenoh semantics a fleet relies on, checked by a third-party peer (eclipse-zenoh, the
Python client) against two gateways: used by gateway/tests/zenoh_interop.rs.

    python semantics_peer.py ENDPOINT...

Prints one JSON object: per robot (rover1 and rover2 are driven), the telemetry seqs seen in 2 s (to check each tick comes
at most once, decimated), the Encoding of each kind of payload, the replies of wildcard
queries, a trajectory submitted as a query (and a bad one), teleop while disarmed, and the
controlled stop by `cmd stop`.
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
    out = {"seqs": {}, "encodings": {}, "errors": []}

    def on_telemetry(sample):
        robot = str(sample.key_expr).split("/")[1]
        out["seqs"].setdefault(robot, []).append(json.loads(sample.payload.to_bytes())["seq"])
        out["encodings"]["telemetry"] = str(sample.encoding)

    def on_error(sample):
        out["errors"].append(json.loads(sample.payload.to_bytes()))
        out["encodings"]["errors"] = str(sample.encoding)

    session.declare_subscriber("ugv/*/telemetry", on_telemetry)
    session.declare_subscriber("ugv/rover1/errors", on_error)
    time.sleep(0.5)
    for seqs in out["seqs"].values():
        seqs.clear()
    time.sleep(2.0)
    seqs = {robot: list(s) for robot, s in out["seqs"].items()}

    def get(selector, payload=None):
        replies = []
        for reply in session.get(selector, payload=payload, timeout=3.0):
            if reply.ok is not None:
                replies.append({"key": str(reply.ok.key_expr), "ok": json.loads(reply.ok.payload.to_bytes()),
                                "encoding": str(reply.ok.encoding)})
            else:
                replies.append({"err": json.loads(reply.err.payload.to_bytes()), "encoding": str(reply.err.encoding)})
        return replies

    out["state_replies"] = get("ugv/*/state")
    out["all_replies"] = sorted(r.get("key", "error") for r in get("ugv/**"))

    # Teleop while disarmed: refused, on errors.
    session.put("ugv/rover1/teleop", json.dumps({"v_mps": 0.3, "omega_radps": 0.0}))
    time.sleep(0.5)
    # A trajectory as a query: the reply is the accepted trajectory; a bad one, the error.
    circle = {"kind": "primitive", "shape": "circle", "radius_m": 1.0, "duration_s": 30}
    out["submitted"] = get("ugv/rover1/submit", json.dumps(circle))
    out["refused"] = get("ugv/rover1/submit", '{"kind": "waypoints", "points": []}')
    session.put("ugv/rover1/cmd", "arm")
    time.sleep(1.5)
    moving = get("ugv/rover1/state")[0]["ok"]
    session.put("ugv/rover1/cmd", "stop")
    time.sleep(3.0)
    stopped = get("ugv/rover1/state")[0]["ok"]
    out["moving"] = {k: moving[k] for k in ("mode", "v_mps", "trajectory_id")}
    out["stopped"] = {k: stopped[k] for k in ("mode", "v_mps", "trajectory_id")}
    session.put("ugv/rover1/cmd", "disarm")
    time.sleep(0.3)
    out["seqs"] = seqs
    print(json.dumps(out))
    session.close()


if __name__ == "__main__":
    main()
