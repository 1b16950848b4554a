//! The vehicle side of the MAVLink mission protocol, sans I/O: messages in, replies and
//! events out, timeouts when polled.
//!
//! Upload: MISSION_COUNT → we send MISSION_REQUEST_INT for each item in turn (re-sent after
//! `item_timeout`, up to `retries` times, then MISSION_ACK OPERATION_CANCELLED), the
//! ground station answers MISSION_ITEM_INT, or the legacy float MISSION_ITEM (then we ask
//! with MISSION_REQUEST from there on); an item out of order is answered by asking for the
//! expected one again → once all are in, [`Event::Uploaded`] with the plan; the caller
//! plans it and sends [`MissionServer::ack`]. Download: MISSION_REQUEST_LIST →
//! MISSION_COUNT, then MISSION_REQUEST_INT → MISSION_ITEM_INT or MISSION_REQUEST →
//! MISSION_ITEM, each in the form asked. MISSION_CLEAR_ALL (or a count of 0, or a mission
//! of only the home slot: how MAVSDK clears an ArduPilot vehicle) clears and acknowledges; MISSION_SET_CURRENT restarts from that item ([`Event::SetCurrent`]; the
//! caller answers MISSION_CURRENT).
//!
//! Only the mission is ours: a FENCE or RALLY `mission_type` (MAVLink 2 extension field) is
//! refused with MAV_MISSION_UNSUPPORTED and never touches the mission; a clear for ALL clears
//! it. Messages addressed to another system or component (0 is everyone) are ignored.
//!
//! Items: MAV_CMD_NAV_WAYPOINT becomes a waypoint; MAV_CMD_DO_CHANGE_SPEED (param2, m/s)
//! caps the speed from where it stands (before the first waypoint: from the start); items
//! that move nothing (camera, gimbal, region of interest, servo, relay, delay) are accepted
//! and skipped, each reported, as autopilots without that hardware do. Frames: LOCAL_NED
//! (x, y in m, × 10⁴ in MISSION_ITEM_INT) and GLOBAL / GLOBAL_RELATIVE_ALT with and without
//! `_INT` (degrees, × 10⁷ in MISSION_ITEM_INT), converted with a configured home on a flat
//! earth (local tangent plane: errors grow with the square of the distance, under 1 cm
//! within 3 km of home at mid latitudes). A refusal carries the MAV_MISSION_RESULT and a
//! sentence naming the item, for a STATUSTEXT.

// GLOBAL_INT frames, MISSION_REQUEST, MISSION_ITEM and MISSION_SET_CURRENT are marked
// superseded in the XML, but ground stations (QGroundControl, MAVProxy, pymavlink) send them.
#![allow(deprecated)]

use std::time::{Duration, Instant};

use mavlink::Message;
use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA, MISSION_REQUEST_INT_DATA, MavCmd, MavFrame,
    MavMessage, MavMissionResult, MavMissionType, MissionState,
};

use crate::frames::enu_from_ned;

/// Most items in a mission.
pub const MAX_ITEMS: u16 = 1000;

/// WGS-84 equatorial radius, m.
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// Where global waypoints are measured from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
}

impl Home {
    /// (east, north) of a point, m, on the tangent plane at home.
    pub fn east_north(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        let north = (lat_deg - self.lat_deg).to_radians() * EARTH_RADIUS_M;
        let east = (lon_deg - self.lon_deg).to_radians()
            * EARTH_RADIUS_M
            * self.lat_deg.to_radians().cos();
        (east, north)
    }

    /// (latitude, longitude) in degrees of a point `east`, `north` metres from home.
    pub fn lat_lon(&self, east: f64, north: f64) -> (f64, f64) {
        let lat = self.lat_deg + (north / EARTH_RADIUS_M).to_degrees();
        let lon =
            self.lon_deg + (east / (EARTH_RADIUS_M * self.lat_deg.to_radians().cos())).to_degrees();
        (lat, lon)
    }
}

/// One waypoint of an uploaded mission, in the core's ENU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionPoint {
    /// The mission item it came from.
    pub seq: u16,
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
    /// Speed cap from this point on, m/s.
    pub speed_mps: Option<f64>,
}

/// What a mission's items make.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MissionPlan {
    /// The waypoints, in order.
    pub points: Vec<MissionPoint>,
    /// A speed change before the first waypoint: the cap from the rover's start.
    pub start_speed_mps: Option<f64>,
    /// Items accepted but not executed (they move nothing), with their command.
    pub skipped: Vec<(u16, MavCmd)>,
    /// Item 0 was the home slot (never driven to).
    pub home_slot: bool,
}

/// Why a mission is refused: the result for MISSION_ACK, and a sentence for the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The MISSION_ACK result.
    pub result: MavMissionResult,
    /// What was wrong, naming the item.
    pub detail: String,
}

fn refuse(result: MavMissionResult, detail: String) -> Refusal {
    Refusal { result, detail }
}

/// What the caller must act on.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A complete upload: plan it, then send [`MissionServer::ack`].
    Uploaded(MissionPlan),
    /// A complete upload refused by its items (the ACK is among the replies).
    Refused(Refusal),
    /// The mission was cleared: stop following it.
    Cleared,
    /// Restart from this item.
    SetCurrent(u16),
}

/// Timeouts, the home position and who we are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionSettings {
    /// Wait for each requested item this long before asking again.
    pub item_timeout: Duration,
    /// Ask this many times more before giving up.
    pub retries: u32,
    /// Home, for global frames.
    pub home: Option<Home>,
    /// Our system and component ids: messages for others are ignored.
    pub ids: (u8, u8),
}

struct Upload {
    peer: (u8, u8),
    count: u16,
    items: Vec<MISSION_ITEM_INT_DATA>,
    deadline: Instant,
    attempts: u32,
    /// The ground station answers with float MISSION_ITEMs: ask with MISSION_REQUEST.
    legacy: bool,
}

/// The mission server of one link.
pub struct MissionServer {
    settings: MissionSettings,
    upload: Option<Upload>,
    /// The accepted mission.
    items: Vec<MISSION_ITEM_INT_DATA>,
    /// Who is waiting for the ACK of a complete upload.
    ack_to: Option<(u8, u8)>,
    staged: Vec<MISSION_ITEM_INT_DATA>,
}

/// Replies and at most one event.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Messages to send back.
    pub replies: Vec<MavMessage>,
    /// What the caller must do.
    pub event: Option<Event>,
}

fn ack(peer: (u8, u8), result: MavMissionResult, mission_type: MavMissionType) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: peer.0,
        target_component: peer.1,
        mavtype: result,
        mission_type,
        ..MISSION_ACK_DATA::DEFAULT
    })
}

const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;

fn request(peer: (u8, u8), seq: u16, legacy: bool) -> MavMessage {
    if legacy {
        return MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: peer.0,
            target_component: peer.1,
            mission_type: MISSION,
        });
    }
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: peer.0,
        target_component: peer.1,
        mission_type: MISSION,
    })
}

/// Whether `frame`'s x, y are latitude and longitude.
fn global(frame: MavFrame) -> bool {
    use MavFrame::*;
    matches!(
        frame,
        MAV_FRAME_GLOBAL
            | MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MAV_FRAME_GLOBAL_INT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

/// The scale of x, y in MISSION_ITEM_INT: degrees × 10⁷ in global frames, m × 10⁴ in local
/// ones, the parameter itself in the mission frame.
fn int_scale(frame: MavFrame) -> f64 {
    match frame {
        f if global(f) => 1e7,
        MavFrame::MAV_FRAME_MISSION => 1.0,
        _ => 1e4,
    }
}

/// A legacy float item as the MISSION_ITEM_INT it stands for.
pub fn int_item(item: &MISSION_ITEM_DATA) -> MISSION_ITEM_INT_DATA {
    let k = int_scale(item.frame);
    MISSION_ITEM_INT_DATA {
        param1: item.param1,
        param2: item.param2,
        param3: item.param3,
        param4: item.param4,
        x: (f64::from(item.x) * k).round() as i32,
        y: (f64::from(item.y) * k).round() as i32,
        z: item.z,
        seq: item.seq,
        command: item.command,
        target_system: item.target_system,
        target_component: item.target_component,
        frame: item.frame,
        current: item.current,
        autocontinue: item.autocontinue,
        mission_type: item.mission_type,
    }
}

/// An item as the legacy float MISSION_ITEM (for a ground station that asks that way).
pub fn float_item(item: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    let k = int_scale(item.frame);
    MISSION_ITEM_DATA {
        param1: item.param1,
        param2: item.param2,
        param3: item.param3,
        param4: item.param4,
        x: (f64::from(item.x) / k) as f32,
        y: (f64::from(item.y) / k) as f32,
        z: item.z,
        seq: item.seq,
        command: item.command,
        target_system: item.target_system,
        target_component: item.target_component,
        frame: item.frame,
        current: item.current,
        autocontinue: item.autocontinue,
        mission_type: item.mission_type,
    }
}

/// Items that move nothing, which a rover without that hardware skips.
fn harmless(command: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        command,
        MAV_CMD_DO_DIGICAM_CONTROL
            | MAV_CMD_DO_DIGICAM_CONFIGURE
            | MAV_CMD_DO_SET_CAM_TRIGG_DIST
            | MAV_CMD_DO_MOUNT_CONTROL
            | MAV_CMD_DO_MOUNT_CONFIGURE
            | MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
            | MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
            | MAV_CMD_DO_SET_ROI
            | MAV_CMD_DO_SET_ROI_LOCATION
            | MAV_CMD_DO_SET_ROI_NONE
            | MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET
            | MAV_CMD_IMAGE_START_CAPTURE
            | MAV_CMD_IMAGE_STOP_CAPTURE
            | MAV_CMD_VIDEO_START_CAPTURE
            | MAV_CMD_VIDEO_STOP_CAPTURE
            | MAV_CMD_DO_SET_SERVO
            | MAV_CMD_DO_SET_RELAY
            | MAV_CMD_NAV_DELAY
            | MAV_CMD_CONDITION_DELAY
    )
}

/// How close to home item 0 must be to be the home slot, not a waypoint, m.
pub const HOME_SLOT_M: f64 = 0.5;

/// The plan of `items` (no points for a mission of only the home slot: an empty mission, as
/// ArduPilot keeps it), or the refusal naming the item at fault.
pub fn mission_points(
    items: &[MISSION_ITEM_INT_DATA],
    home: Option<Home>,
) -> Result<MissionPlan, Refusal> {
    let mut plan = MissionPlan::default();
    for item in items {
        let seq = item.seq;
        match item.command {
            MavCmd::MAV_CMD_NAV_WAYPOINT => {
                let (x, y) = (f64::from(item.x), f64::from(item.y));
                let (x_m, y_m) = match item.frame {
                    MavFrame::MAV_FRAME_LOCAL_NED => enu_from_ned(x * 1e-4, y * 1e-4),
                    MavFrame::MAV_FRAME_GLOBAL
                    | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                    | MavFrame::MAV_FRAME_GLOBAL_INT
                    | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
                        let home = home.ok_or_else(|| {
                            refuse(
                                MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
                                format!("item {seq}: a global frame needs ground_station.home"),
                            )
                        })?;
                        let (lat, lon) = (x * 1e-7, y * 1e-7);
                        if !((-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon)) {
                            return Err(refuse(
                                MavMissionResult::MAV_MISSION_INVALID_PARAM5_X,
                                format!("item {seq}: lat {lat}, lon {lon} is not on Earth"),
                            ));
                        }
                        home.east_north(lat, lon)
                    }
                    f => {
                        return Err(refuse(
                            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
                            format!("item {seq}: frame {f:?} is not supported"),
                        ));
                    }
                };
                // Item 0 at home is the home slot QGroundControl and MAVProxy write for an
                // ArduPilot vehicle: ArduPilot never drives to it, and neither do we.
                if seq == 0 && x_m.hypot(y_m) <= HOME_SLOT_M {
                    plan.home_slot = true;
                    continue;
                }
                plan.points.push(MissionPoint { seq, x_m, y_m, speed_mps: None });
            }
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                let s = f64::from(item.param2);
                if !(s.is_finite() && s > 0.0) {
                    return Err(refuse(
                        MavMissionResult::MAV_MISSION_INVALID_PARAM2,
                        format!("item {seq}: DO_CHANGE_SPEED to {s} m/s"),
                    ));
                }
                match plan.points.last_mut() {
                    Some(p) => p.speed_mps = Some(s),
                    None => plan.start_speed_mps = Some(s),
                }
            }
            c if harmless(c) => plan.skipped.push((seq, c)),
            c => {
                return Err(refuse(
                    MavMissionResult::MAV_MISSION_UNSUPPORTED,
                    format!("item {seq}: {c:?} is not supported by a rover without it"),
                ));
            }
        }
    }
    let only_home = plan.home_slot && items.len() == 1;
    if plan.points.is_empty() && !only_home {
        return Err(refuse(MavMissionResult::MAV_MISSION_INVALID, "no waypoint".into()));
    }
    Ok(plan)
}

/// The mission type of a mission message, MISSION for the rest.
fn mission_type(msg: &MavMessage) -> MavMissionType {
    match msg {
        MavMessage::MISSION_COUNT(m) => m.mission_type,
        MavMessage::MISSION_ITEM_INT(m) => m.mission_type,
        MavMessage::MISSION_ITEM(m) => m.mission_type,
        MavMessage::MISSION_REQUEST_LIST(m) => m.mission_type,
        MavMessage::MISSION_REQUEST_INT(m) => m.mission_type,
        MavMessage::MISSION_REQUEST(m) => m.mission_type,
        MavMessage::MISSION_CLEAR_ALL(m) => m.mission_type,
        _ => MISSION,
    }
}

impl MissionServer {
    /// A server with no mission.
    pub fn new(settings: MissionSettings) -> Self {
        MissionServer {
            settings,
            upload: None,
            items: Vec::new(),
            ack_to: None,
            staged: Vec::new(),
        }
    }

    /// The accepted mission's items.
    pub fn items(&self) -> &[MISSION_ITEM_INT_DATA] {
        &self.items
    }

    /// MISSION_CURRENT for item `seq` in `state`, with the mission's size.
    pub fn current(&self, seq: u16, state: MissionState) -> MavMessage {
        let state =
            if self.items.is_empty() { MissionState::MISSION_STATE_NO_MISSION } else { state };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq,
            total: self.items.len() as u16,
            mission_state: state,
            ..MISSION_CURRENT_DATA::DEFAULT
        })
    }

    /// The ACK of the upload last reported as [`Event::Uploaded`]: accepted (the mission
    /// becomes current) or refused with `result`.
    pub fn ack(&mut self, result: MavMissionResult) -> Option<MavMessage> {
        let peer = self.ack_to.take()?;
        let staged = std::mem::take(&mut self.staged);
        if result == MavMissionResult::MAV_MISSION_ACCEPTED {
            self.items = staged;
        }
        Some(ack(peer, result, MISSION))
    }

    fn for_us(&self, msg: &MavMessage) -> bool {
        let (system, component) = self.settings.ids;
        let to = |id: Option<u8>, own: u8| id.is_none_or(|t| t == 0 || t == own);
        to(msg.target_system_id(), system) && to(msg.target_component_id(), component)
    }

    /// One message from `peer` (system, component).
    pub fn handle(&mut self, peer: (u8, u8), msg: &MavMessage, now: Instant) -> Outcome {
        let mut out = Outcome::default();
        if !self.for_us(msg) {
            return out;
        }
        let kind = mission_type(msg);
        let clear_all = matches!(msg, MavMessage::MISSION_CLEAR_ALL(_))
            && kind == MavMissionType::MAV_MISSION_TYPE_ALL;
        if kind != MISSION && !clear_all {
            // Fence and rally points are not ours to keep: refused, the mission untouched.
            if !matches!(msg, MavMessage::MISSION_ACK(_)) {
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_UNSUPPORTED, kind));
            }
            return out;
        }
        match msg {
            MavMessage::MISSION_COUNT(c) if c.count == 0 => {
                self.upload = None;
                self.items.clear();
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED, MISSION));
                out.event = Some(Event::Cleared);
            }
            MavMessage::MISSION_COUNT(c) if c.count > MAX_ITEMS => {
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_NO_SPACE, MISSION));
            }
            MavMessage::MISSION_COUNT(c) => {
                self.upload = Some(Upload {
                    peer,
                    count: c.count,
                    items: Vec::with_capacity(usize::from(c.count)),
                    deadline: now + self.settings.item_timeout,
                    attempts: 0,
                    legacy: false,
                });
                out.replies.push(request(peer, 0, false));
            }
            MavMessage::MISSION_ITEM_INT(item) => {
                self.receive(peer, item.clone(), false, now, &mut out)
            }
            MavMessage::MISSION_ITEM(item) => {
                self.receive(peer, int_item(item), true, now, &mut out)
            }
            MavMessage::MISSION_REQUEST_LIST(_) => {
                out.replies.push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: self.items.len() as u16,
                    target_system: peer.0,
                    target_component: peer.1,
                    mission_type: MISSION,
                    ..MISSION_COUNT_DATA::DEFAULT
                }));
            }
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA { seq, .. })
            | MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA { seq, .. }) => {
                let legacy = matches!(msg, MavMessage::MISSION_REQUEST(_));
                match self.items.get(usize::from(*seq)) {
                    Some(item) => {
                        let item = MISSION_ITEM_INT_DATA {
                            target_system: peer.0,
                            target_component: peer.1,
                            ..item.clone()
                        };
                        out.replies.push(if legacy {
                            MavMessage::MISSION_ITEM(float_item(&item))
                        } else {
                            MavMessage::MISSION_ITEM_INT(item)
                        });
                    }
                    None => out.replies.push(ack(
                        peer,
                        MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                        MISSION,
                    )),
                }
            }
            MavMessage::MISSION_CLEAR_ALL(_) => {
                self.upload = None;
                self.items.clear();
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED, kind));
                out.event = Some(Event::Cleared);
            }
            MavMessage::MISSION_SET_CURRENT(s) => {
                // The caller answers MISSION_CURRENT: the new item, or the unchanged one.
                out.event = Some(Event::SetCurrent(s.seq));
            }
            _ => {}
        }
        out
    }

    fn receive(
        &mut self,
        peer: (u8, u8),
        item: MISSION_ITEM_INT_DATA,
        legacy: bool,
        now: Instant,
        out: &mut Outcome,
    ) {
        let Some(up) = self.upload.as_mut().filter(|u| u.peer == peer) else {
            return;
        };
        up.legacy |= legacy;
        let expected = up.items.len() as u16;
        if item.seq != expected {
            out.replies.push(request(peer, expected, up.legacy));
            return;
        }
        up.items.push(item);
        (up.deadline, up.attempts) = (now + self.settings.item_timeout, 0);
        if up.items.len() < usize::from(up.count) {
            out.replies.push(request(peer, expected + 1, up.legacy));
            return;
        }
        let items = self.upload.take().map(|u| u.items).unwrap_or_default();
        match mission_points(&items, self.settings.home) {
            Ok(plan) if plan.points.is_empty() => {
                self.items.clear();
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED, MISSION));
                out.event = Some(Event::Cleared);
            }
            Ok(plan) => {
                (self.staged, self.ack_to) = (items, Some(peer));
                out.event = Some(Event::Uploaded(plan));
            }
            Err(refusal) => {
                out.replies.push(ack(peer, refusal.result, MISSION));
                out.event = Some(Event::Refused(refusal));
            }
        }
    }

    /// Timeouts: the request for an overdue item again, or, after the last retry, a
    /// cancelled upload.
    pub fn poll(&mut self, now: Instant) -> Option<MavMessage> {
        let up = self.upload.as_mut().filter(|u| now >= u.deadline)?;
        if up.attempts >= self.settings.retries {
            let peer = up.peer;
            self.upload = None;
            return Some(ack(peer, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED, MISSION));
        }
        up.attempts += 1;
        up.deadline = now + self.settings.item_timeout;
        Some(request(up.peer, up.items.len() as u16, up.legacy))
    }

    /// The plan from item `from` of the accepted mission on (MISSION_SET_CURRENT,
    /// DO_SET_MISSION_CURRENT, MISSION_START): a speed change before it still applies.
    pub fn points_from(&self, from: u16) -> Result<MissionPlan, Refusal> {
        let start = self.items.iter().position(|i| i.seq == from).ok_or_else(|| {
            refuse(
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                format!("item {from}: the mission has {} items", self.items.len()),
            )
        })?;
        let speed_before = self.items[..start]
            .iter()
            .filter(|i| i.command == MavCmd::MAV_CMD_DO_CHANGE_SPEED)
            .map(|i| f64::from(i.param2))
            .next_back();
        let mut plan = mission_points(&self.items[start..], self.settings.home)?;
        plan.start_speed_mps = plan.start_speed_mps.or(speed_before);
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{MISSION_CLEAR_ALL_DATA, MISSION_REQUEST_LIST_DATA};

    use super::*;

    const GCS: (u8, u8) = (255, 190);

    fn settings() -> MissionSettings {
        MissionSettings {
            item_timeout: Duration::from_millis(100),
            retries: 2,
            home: Some(Home { lat_deg: 47.0, lon_deg: 8.0 }),
            ids: (1, 1),
        }
    }

    fn local(seq: u16, north: f64, east: f64) -> MavMessage {
        MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            seq,
            x: (north * 1e4) as i32,
            y: (east * 1e4) as i32,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            autocontinue: 1,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        })
    }

    fn count(n: u16) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            target_system: 1,
            target_component: 1,
            ..MISSION_COUNT_DATA::DEFAULT
        })
    }

    fn requested(out: &Outcome) -> Option<u16> {
        match out.replies.first() {
            Some(MavMessage::MISSION_REQUEST_INT(r)) => Some(r.seq),
            _ => None,
        }
    }

    #[test]
    fn an_upload_asks_for_each_item_and_yields_enu_waypoints() {
        let now = Instant::now();
        let mut s = MissionServer::new(settings());
        assert_eq!(requested(&s.handle(GCS, &count(2), now)), Some(0));
        assert_eq!(requested(&s.handle(GCS, &local(0, 3.0, 1.0), now)), Some(1));
        let out = s.handle(GCS, &local(1, 4.0, -2.0), now);
        let Some(Event::Uploaded(plan)) = out.event else { panic!("{out:?}") };
        let points = plan.points;
        assert_eq!((points[0].x_m, points[0].y_m), (1.0, 3.0), "NED (3 N, 1 E) is ENU (1, 3)");
        assert_eq!((points[1].x_m, points[1].y_m), (-2.0, 4.0));
        assert!(s.items().is_empty(), "not current before the caller accepts it");
        let Some(MavMessage::MISSION_ACK(a)) = s.ack(MavMissionResult::MAV_MISSION_ACCEPTED) else {
            panic!()
        };
        assert_eq!((a.target_system, a.mavtype), (255, MavMissionResult::MAV_MISSION_ACCEPTED));
        assert_eq!(s.items().len(), 2);
    }

    #[test]
    fn out_of_order_items_are_asked_for_again_and_silence_is_retried_then_cancelled() {
        let t0 = Instant::now();
        let mut s = MissionServer::new(settings());
        s.handle(GCS, &count(2), t0);
        assert_eq!(requested(&s.handle(GCS, &local(1, 0.0, 0.0), t0)), Some(0));
        assert!(s.poll(t0 + Duration::from_millis(50)).is_none(), "not overdue yet");
        for i in 1..=2 {
            let t = t0 + Duration::from_millis(120 * i);
            assert!(matches!(s.poll(t), Some(MavMessage::MISSION_REQUEST_INT(r)) if r.seq == 0));
        }
        let Some(MavMessage::MISSION_ACK(a)) = s.poll(t0 + Duration::from_secs(1)) else {
            panic!()
        };
        assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
        assert!(s.poll(t0 + Duration::from_secs(2)).is_none(), "upload abandoned");
    }

    #[test]
    fn global_items_use_the_flat_earth_at_home_and_need_a_home() {
        let home = Home { lat_deg: 47.0, lon_deg: 8.0 };
        // 0.001° north is 111.3 m; 0.001° east is 111.3 m × cos 47° = 75.9 m.
        let (e, n) = home.east_north(47.001, 8.001);
        assert!((n - 111.32).abs() < 0.01 && (e - 75.92).abs() < 0.01, "{e} {n}");
        let (lat, lon) = home.lat_lon(e, n);
        assert!((lat - 47.001).abs() < 1e-12 && (lon - 8.001).abs() < 1e-12, "the inverse");
        let item = MISSION_ITEM_INT_DATA {
            x: 470_010_000,
            y: 80_010_000,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        let p = mission_points(std::slice::from_ref(&item), Some(home)).expect("with home");
        assert!((p.points[0].y_m - 111.32).abs() < 0.01);
        let refused = mission_points(&[item], None).unwrap_err();
        assert_eq!(refused.result, MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
        assert!(refused.detail.contains("ground_station.home"), "{refused:?}");
    }

    #[test]
    fn unsupported_items_are_refused_naming_them_and_speed_changes_act_where_they_stand() {
        let mut land = MISSION_ITEM_INT_DATA {
            seq: 4,
            command: MavCmd::MAV_CMD_NAV_LAND,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        let refused = mission_points(&[land.clone()], None).unwrap_err();
        assert_eq!(refused.result, MavMissionResult::MAV_MISSION_UNSUPPORTED);
        assert!(refused.detail.starts_with("item 4: MAV_CMD_NAV_LAND"), "{refused:?}");
        land.command = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
        land.param2 = 0.5;
        let MavMessage::MISSION_ITEM_INT(wp1) = local(1, 1.0, 0.0) else { unreachable!() };
        let MavMessage::MISSION_ITEM_INT(wp2) = local(3, 2.0, 0.0) else { unreachable!() };
        // Before the first waypoint: from the start.
        let p = mission_points(&[land.clone(), wp1.clone()], None).expect("valid");
        assert_eq!(
            (p.points.len(), p.start_speed_mps, p.points[0].speed_mps),
            (1, Some(0.5), None)
        );
        // After a waypoint: from that waypoint on, not from the next one.
        let p = mission_points(&[wp1, land, wp2], None).expect("valid");
        assert_eq!(
            (p.start_speed_mps, p.points[0].speed_mps, p.points[1].speed_mps),
            (None, Some(0.5), None)
        );
        assert_eq!(
            mission_points(&[], None).unwrap_err().result,
            MavMissionResult::MAV_MISSION_INVALID
        );
    }

    #[test]
    fn item_0_at_home_is_the_home_slot_not_a_waypoint() {
        let home = Home { lat_deg: 47.0, lon_deg: 8.0 };
        let at = |seq, lat: f64, lon: f64| MISSION_ITEM_INT_DATA {
            seq,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        let p = mission_points(&[at(0, 47.0, 8.0), at(1, 47.0, 8.0001)], Some(home)).unwrap();
        assert_eq!(
            p.points.iter().map(|p| p.seq).collect::<Vec<_>>(),
            [1],
            "home is not driven to"
        );
        // Away from home, item 0 is a waypoint (MAVSDK and our own scripts start there).
        let p = mission_points(&[at(0, 47.0, 8.0001), at(1, 47.0, 8.0002)], Some(home)).unwrap();
        assert_eq!(p.points.len(), 2);
        // Elsewhere in the mission, home is a waypoint like any other.
        let p = mission_points(&[at(0, 47.0, 8.0001), at(1, 47.0, 8.0)], Some(home)).unwrap();
        assert_eq!(p.points.len(), 2);
    }

    #[test]
    fn items_that_move_nothing_are_skipped_and_reported_not_refused() {
        let camera = MISSION_ITEM_INT_DATA {
            seq: 0,
            command: MavCmd::MAV_CMD_DO_DIGICAM_CONTROL,
            frame: MavFrame::MAV_FRAME_MISSION,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        let delay =
            MISSION_ITEM_INT_DATA { seq: 2, command: MavCmd::MAV_CMD_NAV_DELAY, ..camera.clone() };
        let MavMessage::MISSION_ITEM_INT(wp) = local(1, 1.0, 0.0) else { unreachable!() };
        let p = mission_points(&[camera, wp, delay], None).expect("accepted");
        assert_eq!(p.points.len(), 1);
        assert_eq!(
            p.skipped,
            vec![(0, MavCmd::MAV_CMD_DO_DIGICAM_CONTROL), (2, MavCmd::MAV_CMD_NAV_DELAY)]
        );
    }

    fn global_item(seq: u16, frame: MavFrame, lat: f64, lon: f64) -> MISSION_ITEM_DATA {
        MISSION_ITEM_DATA {
            seq,
            x: lat as f32,
            y: lon as f32,
            z: 5.0,
            frame,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            ..MISSION_ITEM_DATA::DEFAULT
        }
    }

    #[test]
    fn every_global_frame_and_the_legacy_float_items_are_accepted() {
        use MavFrame::*;
        for frame in [
            MAV_FRAME_GLOBAL,
            MAV_FRAME_GLOBAL_RELATIVE_ALT,
            MAV_FRAME_GLOBAL_INT,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ] {
            let item = int_item(&global_item(0, frame, 47.001, 8.0));
            let p = mission_points(&[item], settings().home)
                .unwrap_or_else(|e| panic!("{frame:?}: {e:?}"));
            // A float latitude resolves about 4e-6° (0.4 m): why MISSION_ITEM_INT exists.
            assert!((p.points[0].y_m - 111.32).abs() < 0.5, "{frame:?}: {:?}", p.points[0]);
        }
        let far = int_item(&global_item(0, MAV_FRAME_GLOBAL, 95.0, 8.0));
        assert_eq!(
            mission_points(&[far], settings().home).unwrap_err().result,
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
        let body = MISSION_ITEM_INT_DATA {
            frame: MAV_FRAME_BODY_NED,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            ..Default::default()
        };
        assert_eq!(
            mission_points(&[body], settings().home).unwrap_err().result,
            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME
        );

        // A legacy upload: float MISSION_ITEMs in reply; we go on asking with MISSION_REQUEST,
        // and a legacy download gets float items back.
        let now = Instant::now();
        let mut s = MissionServer::new(settings());
        s.handle(GCS, &count(2), now);
        let out = s.handle(
            GCS,
            &MavMessage::MISSION_ITEM(global_item(0, MAV_FRAME_GLOBAL_RELATIVE_ALT, 47.0005, 8.0)),
            now,
        );
        assert!(
            matches!(out.replies[0], MavMessage::MISSION_REQUEST(ref r) if r.seq == 1),
            "{out:?}"
        );
        let out = s.handle(
            GCS,
            &MavMessage::MISSION_ITEM(global_item(1, MAV_FRAME_GLOBAL_RELATIVE_ALT, 47.001, 8.0)),
            now,
        );
        assert!(
            matches!(out.event, Some(Event::Uploaded(ref p)) if p.points.len() == 2),
            "{out:?}"
        );
        s.ack(MavMissionResult::MAV_MISSION_ACCEPTED);
        assert!((s.items()[1].x - 470_010_000).abs() < 50, "stored as MISSION_ITEM_INT (degE7)");
        let legacy =
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA { seq: 1, ..Default::default() });
        let MavMessage::MISSION_ITEM(back) = &s.handle(GCS, &legacy, now).replies[0] else {
            panic!()
        };
        assert!((back.x - 47.001).abs() < 1e-5 && back.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT);
    }

    #[test]
    fn fence_rally_and_other_systems_never_touch_the_mission() {
        let now = Instant::now();
        let mut s = MissionServer::new(settings());
        s.handle(GCS, &count(1), now);
        s.handle(GCS, &local(0, 1.0, 1.0), now);
        s.ack(MavMissionResult::MAV_MISSION_ACCEPTED);
        for kind in [MavMissionType::MAV_MISSION_TYPE_FENCE, MavMissionType::MAV_MISSION_TYPE_RALLY]
        {
            let msgs = [
                MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
                    target_system: 1,
                    target_component: 1,
                    mission_type: kind,
                }),
                MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 0,
                    mission_type: kind,
                    ..MISSION_COUNT_DATA::DEFAULT
                }),
                MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 3,
                    mission_type: kind,
                    ..MISSION_COUNT_DATA::DEFAULT
                }),
                MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                    mission_type: kind,
                    ..Default::default()
                }),
            ];
            for m in &msgs {
                let out = s.handle(GCS, m, now);
                assert!(out.event.is_none(), "{kind:?}: {out:?}");
                assert!(
                    matches!(out.replies[0], MavMessage::MISSION_ACK(ref a)
                    if a.mavtype == MavMissionResult::MAV_MISSION_UNSUPPORTED && a.mission_type == kind),
                    "{out:?}"
                );
                assert_eq!(s.items().len(), 1, "{kind:?} touched the mission");
            }
        }
        // Addressed to system 42, or to another component: ignored.
        for (system, component) in [(42, 0), (1, 99)] {
            let clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
                target_system: system,
                target_component: component,
                mission_type: MISSION,
            });
            let out = s.handle(GCS, &clear, now);
            assert!(out.replies.is_empty() && out.event.is_none(), "{out:?}");
        }
        assert_eq!(s.items().len(), 1);
        // A clear for ALL is ours too.
        let all = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 0,
            target_component: 0,
            mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
        });
        assert_eq!(s.handle(GCS, &all, now).event, Some(Event::Cleared));
        assert!(s.items().is_empty());
        let MavMessage::MISSION_CURRENT(c) = s.current(0, MissionState::MISSION_STATE_ACTIVE)
        else {
            panic!()
        };
        assert_eq!((c.total, c.mission_state), (0, MissionState::MISSION_STATE_NO_MISSION));
    }

    #[test]
    fn a_restart_keeps_the_speed_in_force_and_refuses_what_is_not_there() {
        let now = Instant::now();
        let mut s = MissionServer::new(settings());
        let speed = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            seq: 1,
            command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            param2: 0.5,
            frame: MavFrame::MAV_FRAME_MISSION,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        });
        s.handle(GCS, &count(3), now);
        s.handle(GCS, &local(0, 1.0, 0.0), now);
        s.handle(GCS, &speed, now);
        s.handle(GCS, &local(2, 2.0, 0.0), now);
        s.ack(MavMissionResult::MAV_MISSION_ACCEPTED);
        let p = s.points_from(2).expect("restart");
        assert_eq!((p.points.len(), p.start_speed_mps), (1, Some(0.5)));
        assert_eq!(
            s.points_from(7).unwrap_err().result,
            MavMissionResult::MAV_MISSION_INVALID_SEQUENCE
        );
        let MavMessage::MISSION_CURRENT(c) = s.current(2, MissionState::MISSION_STATE_ACTIVE)
        else {
            panic!()
        };
        assert_eq!((c.seq, c.total, c.mission_state), (2, 3, MissionState::MISSION_STATE_ACTIVE));
    }

    #[test]
    fn a_mission_of_only_the_home_slot_is_a_clear_as_mavsdk_sends_it() {
        let now = Instant::now();
        let mut s = MissionServer::new(settings());
        s.handle(GCS, &count(2), now);
        s.handle(GCS, &local(0, 1.0, 1.0), now);
        s.handle(GCS, &local(1, 2.0, 1.0), now);
        s.ack(MavMissionResult::MAV_MISSION_ACCEPTED);
        assert_eq!(s.items().len(), 2);
        s.handle(GCS, &count(1), now);
        let out = s.handle(GCS, &local(0, 0.0, 0.0), now);
        assert_eq!(out.event, Some(Event::Cleared), "{out:?}");
        assert!(
            matches!(out.replies[0], MavMessage::MISSION_ACK(ref a)
                if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED),
            "{out:?}"
        );
        assert!(s.items().is_empty());
        // Alone but away from home, item 0 is a waypoint: a mission, not a clear.
        s.handle(GCS, &count(1), now);
        let out = s.handle(GCS, &local(0, 1.0, 0.0), now);
        assert!(matches!(out.event, Some(Event::Uploaded(_))), "{out:?}");
    }

    #[test]
    fn clear_download_and_set_current_behave_as_ground_stations_expect() {
        let now = Instant::now();
        let mut s = MissionServer::new(settings());
        s.handle(GCS, &count(1), now);
        s.handle(GCS, &local(0, 1.0, 1.0), now);
        s.ack(MavMissionResult::MAV_MISSION_ACCEPTED);
        let list = MavMessage::MISSION_REQUEST_LIST(Default::default());
        assert!(
            matches!(s.handle(GCS, &list, now).replies[0], MavMessage::MISSION_COUNT(ref c) if c.count == 1)
        );
        let req = MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: 0,
            ..Default::default()
        });
        assert!(
            matches!(s.handle(GCS, &req, now).replies[0], MavMessage::MISSION_ITEM_INT(ref i) if i.x == 10_000)
        );
        let set = MavMessage::MISSION_SET_CURRENT(Default::default());
        assert_eq!(s.handle(GCS, &set, now).event, Some(Event::SetCurrent(0)));
        let clear = MavMessage::MISSION_CLEAR_ALL(Default::default());
        assert_eq!(s.handle(GCS, &clear, now).event, Some(Event::Cleared));
        assert!(s.items().is_empty());
        assert!(matches!(s.handle(GCS, &count(MAX_ITEMS + 1), now).replies[0],
            MavMessage::MISSION_ACK(ref a) if a.mavtype == MavMissionResult::MAV_MISSION_NO_SPACE));
    }
}
