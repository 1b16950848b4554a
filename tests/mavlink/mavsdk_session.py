"""MAVSDK (the `mavsdk` PyPI wheel, MAVSDK's C++ library underneath: an independent MAVLink
implementation) as a ground tool uses it: discover the autopilot, read the position
(GLOBAL_POSITION_INT), read and write a parameter with the param plugin, upload a mission
with the mission plugin, arm, start it, follow its progress to the end, then return to
launch, and clear the mission with mission_raw. Prints a JSON summary on its last line.

usage: mavsdk_session.py --link udpout://127.0.0.1:PORT --points '[[lat, lon], ...]' --speed S
"""

import argparse
import json
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry


def follow(mission):
    """The mission's (current, total) as it changes, until it is finished (60 s at most)."""
    progress, deadline = [], time.monotonic() + 60
    while time.monotonic() < deadline:
        pr = mission.mission_progress()
        if not progress or progress[-1] != [pr.current, pr.total]:
            progress.append([pr.current, pr.total])
        if mission.is_mission_finished():
            break
        time.sleep(0.1)
    return progress


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--link", required=True)
    p.add_argument("--points", required=True)
    p.add_argument("--speed", type=float, required=True)
    a = p.parse_args()
    out = {}
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    out["connection"] = int(mavsdk.add_any_connection(a.link))
    system = mavsdk.first_autopilot(10.0)
    if system is None:
        raise SystemExit("MAVSDK found no autopilot")
    telemetry, param = Telemetry(system), Param(system)
    mission, action = Mission(system), Action(system)
    time.sleep(1.0)
    pos = telemetry.position()
    out["position"] = [pos.latitude_deg, pos.longitude_deg]
    out["mode_before"] = telemetry.flight_mode().name
    out["k1"] = param.get_param_float("K1")
    out["set_gamma1"] = param.set_param_float("GAMMA1", 9.5).name
    out["gamma1"] = param.get_param_float("GAMMA1")
    # ArduPilot Rover's name for the mission speed, as MAVSDK users ask for it.
    out["cruise_speed"] = param.get_param_float("CRUISE_SPEED")
    out["set_cruise_speed"] = param.set_param_float("CRUISE_SPEED", 0.4).name
    items = [
        MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=0.0,
                    speed_m_s=a.speed, is_fly_through=True)
        for lat, lon in json.loads(a.points)
    ]
    out["upload"] = mission.upload_mission(MissionPlan(items)).name
    out["downloaded"] = [[i.latitude_deg, i.longitude_deg] for i in mission.download_mission().mission_items]
    out["arm"] = action.arm().name
    out["start"] = mission.start_mission().name
    out["progress"] = follow(mission)
    out["mode_in_mission"] = telemetry.flight_mode().name
    pos = telemetry.position()
    out["end"] = [pos.latitude_deg, pos.longitude_deg]
    out["rtl"] = action.return_to_launch().name
    deadline = time.monotonic() + 3  # the HEARTBEAT that shows it comes at 1 Hz
    while telemetry.flight_mode().name != "RETURN_TO_LAUNCH" and time.monotonic() < deadline:
        time.sleep(0.1)
    out["mode_after_rtl"] = telemetry.flight_mode().name
    out["hold"] = action.hold().name
    # A second mission after the first finished, as MAVSDK starts every mission: upload,
    # arm (already armed), start; followed to its end. RTL left the rover at home facing
    # north-east: the same mission again is one it can start.
    again = [MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=0.0,
                         speed_m_s=a.speed, is_fly_through=True)
             for lat, lon in json.loads(a.points)]
    out["second_upload"] = mission.upload_mission(MissionPlan(again)).name
    out["second_arm"] = action.arm().name
    out["second_start"] = mission.start_mission().name
    out["second_progress"] = follow(mission)
    pos = telemetry.position()
    out["second_end"] = [pos.latitude_deg, pos.longitude_deg]
    out["disarm"] = action.disarm().name
    # Clearing: mission_raw's clear (MAVSDK 4.1 refuses it itself for this vehicle, sending
    # nothing: recorded, not asserted), then the mission plugin's.
    mission_raw = MissionRaw(system)
    try:
        out["raw_clear"] = mission_raw.clear_mission().name
    except Exception as e:  # noqa: BLE001 (MAVSDK raises its result)
        out["raw_clear"] = str(e)
    out["clear"] = mission.clear_mission().name
    out["after_clear"] = len(mission_raw.download_mission())
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
