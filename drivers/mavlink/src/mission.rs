//! The vehicle side of the MAVLink mission protocol, sans I/O: messages in, replies and
//! events out, timeouts when polled.
//!
//! Upload: MISSION_COUNT → we send MISSION_REQUEST_INT for each item in turn (re-sent after
//! `item_timeout`, up to `retries` times, then MISSION_ACK OPERATION_CANCELLED), the
//! ground station answers MISSION_ITEM_INT (an item out of order is answered by asking for
//! the expected one again) → once all are in, [`Event::Uploaded`] with the waypoints; the
//! caller plans them and sends [`MissionServer::ack`]. Download: MISSION_REQUEST_LIST →
//! MISSION_COUNT, MISSION_REQUEST_INT / MISSION_REQUEST → MISSION_ITEM_INT, then the ground
//! station's ACK. MISSION_CLEAR_ALL (or a count of 0) clears and acknowledges;
//! MISSION_SET_CURRENT restarts from that item ([`Event::SetCurrent`]; the caller answers
//! MISSION_CURRENT when the restart is planned) or, out of range, is refused.
//!
//! Items: MAV_CMD_NAV_WAYPOINT becomes a waypoint; MAV_CMD_DO_CHANGE_SPEED (param2, m/s)
//! caps the speed from the next waypoint on. Frames: MAV_FRAME_LOCAL_NED (x, y in m × 10⁴,
//! as MISSION_ITEM_INT encodes local positions) and MAV_FRAME_GLOBAL_INT /
//! GLOBAL_RELATIVE_ALT_INT (degE7), converted with a configured home on a flat earth (local
//! tangent plane: errors grow with the square of the distance, under 1 cm within 3 km of
//! home at mid latitudes). Anything else is refused with the matching MAV_MISSION_RESULT.

// GLOBAL_INT frames, MISSION_REQUEST and MISSION_SET_CURRENT are marked superseded in the
// XML, but ground stations (QGroundControl, MAVProxy, pymavlink) still send them.
#![allow(deprecated)]

use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA, MavCmd,
    MavFrame, MavMessage, MavMissionResult,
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

/// What the caller must act on.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A complete upload: plan it, then send [`MissionServer::ack`].
    Uploaded(Vec<MissionPoint>),
    /// The mission was cleared: stop following it.
    Cleared,
    /// Restart from this item.
    SetCurrent(u16),
}

/// Timeouts and the home position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionSettings {
    /// Wait for each requested item this long before asking again.
    pub item_timeout: Duration,
    /// Ask this many times more before giving up.
    pub retries: u32,
    /// Home, for global frames.
    pub home: Option<Home>,
}

struct Upload {
    peer: (u8, u8),
    count: u16,
    items: Vec<MISSION_ITEM_INT_DATA>,
    deadline: Instant,
    attempts: u32,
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

fn ack(peer: (u8, u8), result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: peer.0,
        target_component: peer.1,
        mavtype: result,
    })
}

fn request(peer: (u8, u8), seq: u16) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: peer.0,
        target_component: peer.1,
    })
}

/// The waypoints of `items`, or the mission result that refuses them.
pub fn mission_points(
    items: &[MISSION_ITEM_INT_DATA],
    home: Option<Home>,
) -> Result<Vec<MissionPoint>, MavMissionResult> {
    let mut points = Vec::new();
    let mut speed = None;
    for item in items {
        match item.command {
            MavCmd::MAV_CMD_NAV_WAYPOINT => {
                let (x_m, y_m) = match item.frame {
                    MavFrame::MAV_FRAME_LOCAL_NED => {
                        enu_from_ned(f64::from(item.x) * 1e-4, f64::from(item.y) * 1e-4)
                    }
                    MavFrame::MAV_FRAME_GLOBAL_INT
                    | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
                        let home = home.ok_or(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)?;
                        home.east_north(f64::from(item.x) * 1e-7, f64::from(item.y) * 1e-7)
                    }
                    _ => return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME),
                };
                points.push(MissionPoint { seq: item.seq, x_m, y_m, speed_mps: speed.take() });
            }
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                let s = f64::from(item.param2);
                if !(s.is_finite() && s > 0.0) {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM2);
                }
                speed = Some(s);
            }
            _ => return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED),
        }
    }
    if points.is_empty() {
        return Err(MavMissionResult::MAV_MISSION_INVALID);
    }
    Ok(points)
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

    /// The ACK of the upload last reported as [`Event::Uploaded`]: accepted (the mission
    /// becomes current) or refused with `result`.
    pub fn ack(&mut self, result: MavMissionResult) -> Option<MavMessage> {
        let peer = self.ack_to.take()?;
        let staged = std::mem::take(&mut self.staged);
        if result == MavMissionResult::MAV_MISSION_ACCEPTED {
            self.items = staged;
        }
        Some(ack(peer, result))
    }

    /// One message from `peer` (system, component).
    pub fn handle(&mut self, peer: (u8, u8), msg: &MavMessage, now: Instant) -> Outcome {
        let mut out = Outcome::default();
        match msg {
            MavMessage::MISSION_COUNT(c) if c.count == 0 => {
                self.upload = None;
                self.items.clear();
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED));
                out.event = Some(Event::Cleared);
            }
            MavMessage::MISSION_COUNT(c) if c.count > MAX_ITEMS => {
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_NO_SPACE));
            }
            MavMessage::MISSION_COUNT(c) => {
                self.upload = Some(Upload {
                    peer,
                    count: c.count,
                    items: Vec::with_capacity(usize::from(c.count)),
                    deadline: now + self.settings.item_timeout,
                    attempts: 0,
                });
                out.replies.push(request(peer, 0));
            }
            MavMessage::MISSION_ITEM_INT(item) => {
                let Some(up) = self.upload.as_mut().filter(|u| u.peer == peer) else {
                    return out;
                };
                let expected = up.items.len() as u16;
                if item.seq != expected {
                    out.replies.push(request(peer, expected));
                    return out;
                }
                up.items.push(item.clone());
                (up.deadline, up.attempts) = (now + self.settings.item_timeout, 0);
                if up.items.len() < usize::from(up.count) {
                    out.replies.push(request(peer, expected + 1));
                    return out;
                }
                let items = self.upload.take().map(|u| u.items).unwrap_or_default();
                match mission_points(&items, self.settings.home) {
                    Ok(points) => {
                        (self.staged, self.ack_to) = (items, Some(peer));
                        out.event = Some(Event::Uploaded(points));
                    }
                    Err(result) => out.replies.push(ack(peer, result)),
                }
            }
            MavMessage::MISSION_REQUEST_LIST(_) => {
                out.replies.push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: self.items.len() as u16,
                    target_system: peer.0,
                    target_component: peer.1,
                }));
            }
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA { seq, .. })
            | MavMessage::MISSION_REQUEST(mavlink::dialects::common::MISSION_REQUEST_DATA {
                seq,
                ..
            }) => match self.items.get(usize::from(*seq)) {
                Some(item) => {
                    out.replies.push(MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                        target_system: peer.0,
                        target_component: peer.1,
                        ..item.clone()
                    }))
                }
                None => out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)),
            },
            MavMessage::MISSION_CLEAR_ALL(_) => {
                self.upload = None;
                self.items.clear();
                out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED));
                out.event = Some(Event::Cleared);
            }
            MavMessage::MISSION_SET_CURRENT(s) => {
                if usize::from(s.seq) < self.items.len() {
                    // The caller answers MISSION_CURRENT once the restart is planned.
                    out.event = Some(Event::SetCurrent(s.seq));
                } else {
                    out.replies.push(ack(peer, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE));
                }
            }
            _ => {}
        }
        out
    }

    /// Timeouts: the request for an overdue item again, or, after the last retry, a
    /// cancelled upload.
    pub fn poll(&mut self, now: Instant) -> Option<MavMessage> {
        let up = self.upload.as_mut().filter(|u| now >= u.deadline)?;
        if up.attempts >= self.settings.retries {
            let peer = up.peer;
            self.upload = None;
            return Some(ack(peer, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED));
        }
        up.attempts += 1;
        up.deadline = now + self.settings.item_timeout;
        Some(request(up.peer, up.items.len() as u16))
    }

    /// Items `from..` of the accepted mission as waypoints (for MISSION_SET_CURRENT).
    pub fn points_from(&self, from: u16) -> Result<Vec<MissionPoint>, MavMissionResult> {
        let start = usize::from(from).min(self.items.len());
        mission_points(&self.items[start..], self.settings.home)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GCS: (u8, u8) = (255, 190);

    fn settings() -> MissionSettings {
        MissionSettings {
            item_timeout: Duration::from_millis(100),
            retries: 2,
            home: Some(Home { lat_deg: 47.0, lon_deg: 8.0 }),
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
        let Some(Event::Uploaded(points)) = out.event else { panic!("{out:?}") };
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
        let item = MISSION_ITEM_INT_DATA {
            x: 470_010_000,
            y: 80_010_000,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        let p = mission_points(std::slice::from_ref(&item), Some(home)).expect("with home");
        assert!((p[0].y_m - 111.32).abs() < 0.01);
        assert_eq!(
            mission_points(&[item], None),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)
        );
    }

    #[test]
    fn unsupported_items_are_refused_with_their_reason_and_speed_changes_apply_forward() {
        let mut land = MISSION_ITEM_INT_DATA {
            command: MavCmd::MAV_CMD_NAV_LAND,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        };
        assert_eq!(
            mission_points(&[land.clone()], None),
            Err(MavMissionResult::MAV_MISSION_UNSUPPORTED)
        );
        land.command = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
        land.param2 = 0.5;
        let MavMessage::MISSION_ITEM_INT(wp) = local(1, 1.0, 0.0) else { unreachable!() };
        let p = mission_points(&[land, wp], None).expect("valid");
        assert_eq!((p.len(), p[0].speed_mps, p[0].seq), (1, Some(0.5), 1));
        assert_eq!(mission_points(&[], None), Err(MavMissionResult::MAV_MISSION_INVALID));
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
