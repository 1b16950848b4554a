//! Structured fuzzing of the MAVLink side (proptest, seeded; failures are kept in
//! `proptest-regressions/`): mission-protocol messages with every field arbitrary (counts,
//! sequence numbers, frames, commands, coordinates, NaN and infinities) in any order, at any
//! time, from two peers, into the mission server; any stream interval; any vehicle ODOMETRY.
//! Nothing panics, a server's answer stays small, an accepted mission's points are finite,
//! and a decoded vehicle state is finite.

#![allow(clippy::unwrap_used)]
// tests fail loudly
// Ground stations still send the superseded messages and frames: they are fuzzed too.
#![allow(deprecated)]

use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA,
    MISSION_SET_CURRENT_DATA, MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType,
    ODOMETRY_DATA,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use ugv_mavlink::frames::state_from_odometry;
use ugv_mavlink::mission::{Event, Home, MissionServer, MissionSettings};
use ugv_mavlink::streams::Schedule;

fn config() -> Config {
    Config { cases: 300, rng_seed: RngSeed::Fixed(0x5eed_3a71), ..Config::default() }
}

fn mission_type() -> impl Strategy<Value = MavMissionType> {
    prop::sample::select(vec![
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MavMissionType::MAV_MISSION_TYPE_FENCE,
        MavMissionType::MAV_MISSION_TYPE_RALLY,
        MavMissionType::MAV_MISSION_TYPE_ALL,
    ])
}

fn frame() -> impl Strategy<Value = MavFrame> {
    prop::sample::select(vec![
        MavFrame::MAV_FRAME_LOCAL_NED,
        MavFrame::MAV_FRAME_GLOBAL,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MavFrame::MAV_FRAME_BODY_NED,
        MavFrame::MAV_FRAME_MISSION,
    ])
}

fn command() -> impl Strategy<Value = MavCmd> {
    prop::sample::select(vec![
        MavCmd::MAV_CMD_NAV_WAYPOINT,
        MavCmd::MAV_CMD_NAV_WAYPOINT,
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        MavCmd::MAV_CMD_NAV_LAND,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MavCmd::MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    ])
}

/// A float that is often plausible and sometimes anything.
fn float() -> impl Strategy<Value = f32> {
    prop_oneof![3 => -20.0f32..20.0, 1 => any::<f32>()]
}

/// A small count or seq, sometimes anything.
fn seq() -> impl Strategy<Value = u16> {
    prop_oneof![4 => 0u16..6, 1 => any::<u16>()]
}

/// Ours (1, 1) mostly, sometimes another system's.
fn target() -> impl Strategy<Value = (u8, u8)> {
    prop_oneof![4 => Just((1u8, 1u8)), 1 => (any::<u8>(), any::<u8>())]
}

fn mission_message() -> impl Strategy<Value = MavMessage> {
    let item_int = (seq(), command(), frame(), (float(), float()), any::<(i32, i32)>(), target());
    let item_int = (item_int, mission_type(), prop_oneof![Just(None), float().prop_map(Some)])
        .prop_map(|((seq, command, frame, (p1, p2), (x, y), t), mission_type, near)| {
            // Coordinates near the origin (local metres, or degrees ×1e7 near home) or anywhere.
            let (x, y) = near.map_or((x, y), |n| ((n * 1e4) as i32, (n * 2e4) as i32));
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                param1: p1,
                param2: p2,
                x,
                y,
                z: 0.0,
                seq,
                command,
                target_system: t.0,
                target_component: t.1,
                frame,
                mission_type,
                ..MISSION_ITEM_INT_DATA::DEFAULT
            })
        });
    let item = (seq(), command(), frame(), (float(), float(), float()), target(), mission_type())
        .prop_map(|(seq, command, frame, (p2, x, y), t, mission_type)| {
            MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
                param2: p2,
                x,
                y,
                seq,
                command,
                target_system: t.0,
                target_component: t.1,
                frame,
                mission_type,
                ..MISSION_ITEM_DATA::DEFAULT
            })
        });
    let count = (seq(), target(), mission_type()).prop_map(|(count, t, mission_type)| {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system: t.0,
            target_component: t.1,
            mission_type,
            ..MISSION_COUNT_DATA::DEFAULT
        })
    });
    let others = (seq(), target(), mission_type(), 0u8..4).prop_map(|(seq, t, mission_type, k)| {
        let (target_system, target_component) = t;
        match k {
            0 => MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                target_system,
                target_component,
                mission_type,
            }),
            1 => MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system,
                target_component,
                mission_type,
            }),
            2 => MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
                target_system,
                target_component,
                mission_type,
            }),
            _ => MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
                seq,
                target_system,
                target_component,
            }),
        }
    });
    let ack = (target(), mission_type()).prop_map(|(t, mission_type)| {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: t.0,
            target_component: t.1,
            mission_type,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            ..MISSION_ACK_DATA::DEFAULT
        })
    });
    prop_oneof![4 => item_int, 2 => item, 3 => count, 3 => others, 1 => ack]
}

/// A whole upload as a ground station makes it: MISSION_COUNT, then each item in order, every
/// item's fields arbitrary.
fn upload() -> impl Strategy<Value = Vec<MavMessage>> {
    let item = (
        command(),
        frame(),
        (float(), float()),
        prop_oneof![Just(None), float().prop_map(Some)],
        any::<(i32, i32)>(),
    );
    prop::collection::vec(item, 1..6).prop_map(|items| {
        let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            ..MISSION_COUNT_DATA::DEFAULT
        });
        let items =
            items.into_iter().enumerate().map(|(seq, (command, frame, (p1, p2), near, (x, y)))| {
                let (x, y) = near.map_or((x, y), |n| ((n * 1e4) as i32, (n * 2e4) as i32));
                MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                    param1: p1,
                    param2: p2,
                    x,
                    y,
                    seq: seq as u16,
                    command,
                    target_system: 1,
                    target_component: 1,
                    frame,
                    ..MISSION_ITEM_INT_DATA::DEFAULT
                })
            });
        std::iter::once(count).chain(items).collect()
    })
}

/// Uploads and stray messages, interleaved.
fn session() -> impl Strategy<Value = Vec<MavMessage>> {
    let part = prop_oneof![1 => upload(), 2 => mission_message().prop_map(|m| vec![m])];
    prop::collection::vec(part, 1..20).prop_map(|parts| parts.concat())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn the_mission_server_answers_anything_briefly_and_plans_only_finite_points(
        messages in session(),
        gaps in prop::collection::vec((0u64..400, prop_oneof![4 => Just((255u8, 190u8)), 1 => Just((254u8, 1u8))]), 120),
        home in prop::option::of((-80.0f64..80.0, -179.0f64..179.0)),
        accept in any::<bool>(),
    ) {
        let mut server = MissionServer::new(MissionSettings {
            item_timeout: Duration::from_millis(300),
            retries: 3,
            home: home.map(|(lat_deg, lon_deg)| Home { lat_deg, lon_deg }),
            ids: (1, 1),
        });
        let mut now = Instant::now();
        for (msg, (ms, peer)) in messages.iter().zip(gaps.iter().cycle()) {
            now += Duration::from_millis(*ms / 4);
            let out = server.handle(*peer, msg, now);
            prop_assert!(out.replies.len() <= 2, "{} replies to {msg:?}", out.replies.len());
            if let Some(Event::Uploaded(plan)) = &out.event {
                for p in &plan.points {
                    prop_assert!(p.x_m.is_finite() && p.y_m.is_finite(), "{p:?} from {msg:?}");
                    prop_assert!(p.speed_mps.is_none_or(|v| v.is_finite() && v > 0.0), "{p:?}");
                }
                let result = if accept {
                    MavMissionResult::MAV_MISSION_ACCEPTED
                } else {
                    MavMissionResult::MAV_MISSION_INVALID
                };
                prop_assert!(server.ack(result).is_some(), "an upload is acknowledged");
            }
            let _ = server.poll(now);
        }
    }

    #[test]
    fn any_stream_interval_is_taken_or_refused(id in 0u32..400, interval in any::<f32>()) {
        let now = Instant::now();
        let mut schedule = Schedule::new(&[(0, Some(Duration::from_secs(1))), (32, None)], now);
        let _ = schedule.set_interval(id, interval, now);
        let _ = schedule.due(now + Duration::from_secs(3600));
    }

    #[test]
    fn a_vehicle_odometry_decodes_to_a_finite_state_or_an_error(
        (x, y, z) in (float(), float(), float()),
        q in [float(), float(), float(), float()],
        (vx, vy, yawspeed) in (float(), float(), float()),
        frame in prop::sample::select(vec![MavFrame::MAV_FRAME_LOCAL_NED, MavFrame::MAV_FRAME_BODY_FRD, MavFrame::MAV_FRAME_LOCAL_FRD, MavFrame::MAV_FRAME_BODY_NED]),
    ) {
        let o = ODOMETRY_DATA {
            x, y, z, q, vx, vy, yawspeed, frame_id: frame, child_frame_id: frame,
            ..ODOMETRY_DATA::DEFAULT
        };
        if let Ok(s) = state_from_odometry(&o) {
            prop_assert!([s.x, s.y, s.theta, s.v, s.omega].iter().all(|v| v.is_finite()), "{s:?}");
        }
    }
}
