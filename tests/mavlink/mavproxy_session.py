"""MAVProxy (PyPI) as an operator drives it, commands typed on its console (its stdin):
`param show` / `param set K1 12`, `wp load` of a QGC WPL 110 file (frame 3 or frame 0, with a
DO_CHANGE_SPEED), `wp list`, `fence clear` / `rally clear`, `mode AUTO`, `arm throttle`.
What the vehicle sent is read back from MAVProxy's own telemetry log (mav.tlog) with
pymavlink. Prints a JSON summary on its last line.

usage: mavproxy_session.py --mavproxy PATH --link udpout:127.0.0.1:PORT --http URL
       --frame 3|0 --points '[[north, east], ...]' --dir DIR
"""

import argparse
import json
import os
import subprocess
import threading
import time
import urllib.request

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

HOME = (47.0, 8.0)
EARTH_M_PER_DEG = 6_378_137.0 * 3.141592653589793 / 180.0


def lat_lon(north, east):
    import math

    lat = HOME[0] + north / EARTH_M_PER_DEG
    lon = HOME[1] + east / (EARTH_M_PER_DEG * math.cos(math.radians(HOME[0])))
    return lat, lon


def wpl(frame, points, speed):
    """A QGC WPL 110 file as MAVProxy and QGroundControl write them: item 0 is home (frame 0,
    current), then a DO_CHANGE_SPEED, then the waypoints."""
    rows = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME[0]:.8f}\t{HOME[1]:.8f}\t0.000000\t1"]
    rows.append(f"1\t0\t{frame}\t178\t1\t{speed}\t-1\t0\t0\t0\t0\t1")
    for i, (n, e) in enumerate(points):
        lat, lon = lat_lon(n, e)
        rows.append(f"{i + 2}\t0\t{frame}\t16\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t0.000000\t1")
    return "\n".join(rows) + "\n"


class Console:
    """MAVProxy with its console on a pipe: type a command, wait for a line."""

    def __init__(self, mavproxy, link, cwd):
        self.p = subprocess.Popen(
            [mavproxy, f"--master={link}", "--source-system=255", "--nodtr"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1,
        )
        self.lines = []
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            with self.lock:
                self.lines.append(line.rstrip())

    def type(self, command):
        self.p.stdin.write(command + "\n")
        self.p.stdin.flush()

    def wait(self, needle, timeout=15.0, since=0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                for i in range(since, len(self.lines)):
                    if needle in self.lines[i]:
                        return i + 1
            time.sleep(0.05)
        raise SystemExit(f"MAVProxy never said {needle!r}; it said: {self.lines[-40:]}")

    def mark(self):
        with self.lock:
            return len(self.lines)

    def since(self, mark):
        with self.lock:
            return self.lines[mark:]


def http_json(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.load(r)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--mavproxy", required=True)
    p.add_argument("--link", required=True)
    p.add_argument("--http", required=True)
    p.add_argument("--frame", type=int, required=True)
    p.add_argument("--points", required=True)
    p.add_argument("--dir", required=True)
    a = p.parse_args()
    points = json.loads(a.points)
    summary = {}

    mp = Console(a.mavproxy, a.link, a.dir)
    mp.wait("online system 1", 20)
    count = len(http_json(a.http + "/v1/params")["params"])  # what HTTP lists, MAVLink does
    mp.wait(f"Received {count} parameters", 20)

    m = mp.mark()
    mp.type("param show K*")
    mp.wait("K5", since=m)
    shown = [l.split(">")[-1].split() for l in mp.since(m)]
    summary["param_show"] = {w[0]: float(w[1]) for w in shown if len(w) == 2 and w[0].startswith("K")}
    m = mp.mark()
    mp.type("param set K1 12")
    time.sleep(1.0)
    summary["k1_http"] = next(q["value"] for q in http_json(a.http + "/v1/params")["params"] if q["name"] == "K1")
    mp.type("param set NOSUCH 1")
    mp.wait("Unable to find parameter", since=m)

    plan = os.path.join(a.dir, "plan.txt")
    with open(plan, "w") as f:
        f.write(wpl(a.frame, points, 0.5))
    m = mp.mark()
    mp.type("wp load plan.txt")  # MAVProxy runs in a.dir (its console splits at spaces)
    mp.wait("Sent all", since=m)
    time.sleep(0.5)
    summary["upload_texts"] = [l for l in mp.since(m) if l.startswith("AP:")]

    def listed():
        m = mp.mark()
        mp.type("wp list")
        mp.wait("Saved waypoints to", since=m)
        return [l for l in mp.since(m) if l[:1].isdigit() and "cur=" in l]

    summary["listed"] = listed()
    # Fence and rally are kept apart: clearing them leaves the mission.
    m = mp.mark()
    mp.type("fence clear")
    mp.type("rally clear")
    time.sleep(1.5)
    summary["fence_rally_texts"] = [l for l in mp.since(m) if "fence" in l.lower() or "rally" in l.lower()]
    summary["listed_after_fence_rally"] = listed()

    m = mp.mark()
    mp.type("mode AUTO")
    mp.wait("AUTO>", since=m)
    mp.type("arm throttle")
    deadline = time.monotonic() + 60
    state, fastest = {}, 0.0
    while time.monotonic() < deadline:
        state = http_json(a.http + "/v1/state")
        fastest = max(fastest, state["vr_mps"])
        if state["mode"] == "finished":
            break
        time.sleep(0.1)
    summary["state"] = state
    summary["fastest_reference_mps"] = fastest
    time.sleep(1.0)
    mp.type("disarm")
    time.sleep(1.0)
    mp.type("exit")
    try:
        mp.p.wait(5)
    except subprocess.TimeoutExpired:
        mp.p.kill()
        mp.p.wait(5)

    log = mavutil.mavlink_connection(os.path.join(a.dir, "mav.tlog"), dialect="common")
    reached, reached_at, statustexts, acks, position = [], [], [], {}, None
    while True:
        msg = log.recv_match(type=["MISSION_ITEM_REACHED", "STATUSTEXT", "COMMAND_ACK", "LOCAL_POSITION_NED"])
        if msg is None:
            break
        if msg.get_type() == "LOCAL_POSITION_NED":
            position = [msg.x, msg.y]
        elif msg.get_type() == "MISSION_ITEM_REACHED":
            reached.append(msg.seq)
            reached_at.append(position)  # where the rover was when it was reported
        elif msg.get_type() == "COMMAND_ACK":
            acks.setdefault(str(msg.command), []).append(msg.result)
        else:
            statustexts.append(msg.text)
    summary["reached"] = reached
    summary["reached_at"] = reached_at
    summary["acks"] = acks  # every COMMAND_ACK the vehicle sent, results by command id
    summary["statustexts"] = statustexts
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
