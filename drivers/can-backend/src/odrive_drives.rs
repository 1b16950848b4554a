//! ODrive CAN Simple as [`Drives`]: the feedback rules of [`Monitor`] and the frames we send.
//!
//! The drives' watchdogs (`axis.config.enable_watchdog`, `watchdog_timeout`) are fed only by
//! [`OdriveEncoder`]: one Set_Input_Torque per axis per control tick, armed or not (zero
//! until both axes report closed loop), and nothing else we send is periodic. If the gateway
//! dies, the frames stop and the drives go idle on their own within their timeout. Arming
//! clears errors and asks for torque control in closed loop; the e-stop is ODrive's Estop.

use std::time::{Duration, Instant};

use socketcan::{CanFrame, Frame};
use ugv_backend::{FaultKind, LinkCounters};
use ugv_odrive_can::DriveProtocol;
use ugv_odrive_can::odrive::{Command, ODrive, decode_command};

use crate::drives::{Drives, Frames, Outcome, SetpointEncoder};
use crate::monitor::Monitor;
use crate::plan::Plan;
use crate::{CanSettings, Geometry};

/// Two ODrive axes.
#[derive(Debug, Clone)]
pub struct OdriveDrives {
    monitor: Monitor<ODrive>,
    nodes: [u8; 2],
}

impl OdriveDrives {
    /// The drives of `settings`, heard from `now` on.
    pub fn new(settings: &CanSettings, now: Instant) -> Self {
        OdriveDrives::with(settings.nodes, settings.geometry, settings.feedback_timeout_s, now)
    }

    fn with(nodes: [u8; 2], geometry: Geometry, timeout_s: f64, now: Instant) -> Self {
        let timeout = Duration::from_secs_f64(timeout_s);
        OdriveDrives { monitor: Monitor::new(ODrive, nodes, geometry, timeout, now), nodes }
    }

    fn each<const N: usize>(&self, frames: impl Fn(u8) -> [CanFrame; N]) -> Frames {
        self.nodes.into_iter().flat_map(frames).collect()
    }
}

/// The tick's Set_Input_Torque to each axis.
#[derive(Debug, Clone)]
pub struct OdriveEncoder {
    nodes: [u8; 2],
}

impl SetpointEncoder for OdriveEncoder {
    fn frames(&mut self, _now: Instant, plan: Plan, motor_torques_nm: [f32; 2]) -> Frames {
        let t = if plan.driving { motor_torques_nm } else { [0.0; 2] };
        self.nodes.into_iter().zip(t).map(|(n, t)| ODrive.torque(n, t)).collect()
    }
}

impl Drives for OdriveDrives {
    type Encoder = OdriveEncoder;

    fn name(&self) -> &'static str {
        "odrive-can"
    }

    fn open(&mut self, _now: Instant) -> Frames {
        // Drives left in closed loop (by a gateway that died, or anyone) go idle.
        self.each(|n| [ODrive.disable(n)])
    }

    fn on_frame(&mut self, now: Instant, stamp: Instant, frame: &CanFrame) -> Outcome {
        let o = self.monitor.handle(now, stamp, frame);
        Outcome {
            state: o.state,
            fault: o.fault,
            send: o.idle.map(|n| ODrive.disable(n)).into_iter().collect(),
        }
    }

    fn poll(&mut self, now: Instant) -> Outcome {
        Outcome { fault: self.monitor.poll(now), ..Outcome::default() }
    }

    fn encoder(&self, _now: Instant) -> OdriveEncoder {
        OdriveEncoder { nodes: self.nodes }
    }

    fn plan(&self) -> Plan {
        Plan { driving: self.monitor.driving(), ..Plan::default() }
    }

    fn arm(&mut self, now: Instant) -> Frames {
        // Armed before the enable frames leave: every heartbeat answering them counts.
        self.monitor.arm(now);
        self.each(|n| {
            let [a, b] = ODrive.enable(n);
            [ODrive.clear_errors(n), a, b]
        })
    }

    fn disarm(&mut self, _now: Instant) -> Frames {
        self.monitor.disarm();
        self.each(|n| [ODrive.torque(n, 0.0), ODrive.disable(n)])
    }

    fn reset(&mut self, now: Instant) -> Frames {
        // Heartbeats still in flight may carry the old error: ignored for one timeout.
        self.monitor.reset(now);
        self.each(|n| [ODrive.clear_errors(n)])
    }

    fn stop(&mut self) -> Frames {
        self.monitor.disarm();
        self.each(|n| [ODrive.torque(n, 0.0), ODrive.estop(n)])
    }

    fn is_estop(&self, frame: &CanFrame) -> bool {
        matches!(decode_command(frame), Ok((n, Command::Estop)) if self.nodes.contains(&n))
    }

    fn estop_filters(&self) -> Vec<(u32, u32)> {
        let id = |n: u8| ODrive.estop::<CanFrame>(n).raw_id();
        self.nodes.iter().map(|&n| (id(n), libc::CAN_SFF_MASK)).collect()
    }

    fn driving(&self) -> bool {
        self.monitor.driving()
    }

    fn readiness(&self, now: Instant) -> Result<(), FaultKind> {
        self.monitor.readiness(now)
    }

    fn counters(&self) -> LinkCounters {
        self.monitor.counters()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use socketcan::EmbeddedFrame;
    use ugv_odrive_can::odrive::{axis_state, cmd};

    const RIGHT: u8 = 1;
    const LEFT: u8 = 0;
    const G: Geometry = Geometry {
        wheel_radius_m: 0.1,
        half_wheelbase_m: 0.25,
        gear_ratio: 1.0,
        direction: [1.0, 1.0],
    };

    fn ms(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    /// (node, command id, torque if a torque frame) of each frame.
    fn decoded(frames: &Frames) -> Vec<(u8, u8, Option<f32>)> {
        frames
            .iter()
            .map(|f| {
                let (node, c) = ((f.raw_id() >> 5) as u8, (f.raw_id() & 0x1F) as u8);
                let torque = (c == cmd::SET_INPUT_TORQUE)
                    .then(|| f32::from_le_bytes(f.data()[..4].try_into().unwrap()));
                (node, c, torque)
            })
            .collect()
    }

    /// Healthy feedback at `at` for both axes in `state`.
    fn feedback(d: &mut OdriveDrives, at: Instant, state: u32) {
        for n in [RIGHT, LEFT] {
            d.on_frame(at, at, &ODrive::heartbeat(n, 0, state as u8));
            d.on_frame(at, at, &ODrive::encoder_estimates(n, 0.0, 0.0));
        }
    }

    #[test]
    fn every_tick_feeds_both_watchdogs_with_zero_torque_until_both_axes_are_closed_loop() {
        let t0 = Instant::now();
        let mut d = OdriveDrives::with([RIGHT, LEFT], G, 0.35, t0);
        let mut encoder = d.encoder(t0);
        let mut tick = |d: &OdriveDrives, at, t| encoder.frames(at, d.plan(), t);
        // Disarmed: a torque frame per axis, zero whatever the loop asks.
        let zero = vec![
            (RIGHT, cmd::SET_INPUT_TORQUE, Some(0.0)),
            (LEFT, cmd::SET_INPUT_TORQUE, Some(0.0)),
        ];
        assert_eq!(decoded(&tick(&d, t0, [1.5, -2.0])), zero);
        let arm = decoded(&d.arm(ms(t0, 1)));
        let c: Vec<u8> = arm.iter().map(|f| f.1).collect();
        assert_eq!(
            c,
            [cmd::CLEAR_ERRORS, cmd::SET_CONTROLLER_MODE, cmd::SET_AXIS_STATE].repeat(2),
            "{arm:?}"
        );
        // Armed, the heartbeats still say idle: still zero.
        feedback(&mut d, ms(t0, 2), axis_state::IDLE);
        assert_eq!(decoded(&tick(&d, ms(t0, 2), [1.5, -2.0])), zero);
        feedback(&mut d, ms(t0, 3), axis_state::CLOSED_LOOP_CONTROL);
        assert_eq!(
            decoded(&tick(&d, ms(t0, 3), [1.5, -2.0])),
            [(RIGHT, cmd::SET_INPUT_TORQUE, Some(1.5)), (LEFT, cmd::SET_INPUT_TORQUE, Some(-2.0))]
        );
        // Disarm: zero torque and idle to both; the next tick's frames are zero again.
        let off: Vec<u8> = decoded(&d.disarm(ms(t0, 4))).iter().map(|f| f.1).collect();
        assert_eq!(off, [cmd::SET_INPUT_TORQUE, cmd::SET_AXIS_STATE].repeat(2));
        assert_eq!(decoded(&tick(&d, ms(t0, 4), [1.5, -2.0])), zero);
    }

    #[test]
    fn the_stop_is_zero_torque_then_estop_and_only_our_estops_count() {
        let t0 = Instant::now();
        let mut d = OdriveDrives::with([RIGHT, LEFT], G, 0.35, t0);
        assert_eq!(
            decoded(&d.stop()),
            [
                (RIGHT, cmd::SET_INPUT_TORQUE, Some(0.0)),
                (RIGHT, cmd::ESTOP, None),
                (LEFT, cmd::SET_INPUT_TORQUE, Some(0.0)),
                (LEFT, cmd::ESTOP, None)
            ]
        );
        assert!(d.is_estop(&ODrive.estop(RIGHT)) && d.is_estop(&ODrive.estop(LEFT)));
        assert!(!d.is_estop(&ODrive.estop(5)), "another node's Estop");
        assert!(!d.is_estop(&ODrive.torque(RIGHT, 0.0)));
        let filters = d.estop_filters();
        assert_eq!(filters, [(0x022, 0x7FF), (0x002, 0x7FF)]);
    }

    #[test]
    fn an_axis_enabled_while_we_are_disarmed_is_sent_idle() {
        let t0 = Instant::now();
        let mut d = OdriveDrives::with([RIGHT, LEFT], G, 0.35, t0);
        let opened = decoded(&d.open(t0));
        assert_eq!(opened, [(RIGHT, cmd::SET_AXIS_STATE, None), (LEFT, cmd::SET_AXIS_STATE, None)]);
        let hb = ODrive::heartbeat(LEFT, 0, axis_state::CLOSED_LOOP_CONTROL as u8);
        let o = d.on_frame(t0, t0, &hb);
        assert_eq!(decoded(&o.send), [(LEFT, cmd::SET_AXIS_STATE, None)]);
    }
}
