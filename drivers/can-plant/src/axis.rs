//! One emulated ODrive axis (firmware 0.5.x), sans-IO: frames addressed to it and the time
//! go in, its state and the torque it applies come out.
//!
//! The axis watchdog follows the firmware (`axis.config.enable_watchdog`,
//! `axis.config.watchdog_timeout`; `CANSimple::do_command` feeds it before dispatching any
//! frame whose node id is the axis's, remote frames and unknown commands included; entering
//! closed loop feeds it once). While the axis is in closed loop and no frame came within
//! the timeout, `AXIS_ERROR_WATCHDOG_TIMER_EXPIRED` (0x800) latches and the axis drops to
//! idle: no torque until `Clear_Errors` and `Set_Axis_State(CLOSED_LOOP_CONTROL)`.

use ugv_odrive_can::odrive::{Command, axis_state, error};

/// An axis: its requested state, mode, setpoint, errors and watchdog.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    closed_loop: bool,
    torque_mode: bool,
    torque_nm: f64,
    error: u32,
    /// `watchdog_timeout` in s when the watchdog is enabled.
    watchdog_s: Option<f64>,
    /// When the watchdog was last fed, s.
    fed_at: f64,
}

impl Axis {
    /// An idle axis, its watchdog enabled with `watchdog_s` (None: disabled).
    pub fn new(watchdog_s: Option<f64>) -> Self {
        Axis {
            closed_loop: false,
            torque_mode: false,
            torque_nm: 0.0,
            error: 0,
            watchdog_s,
            fed_at: 0.0,
        }
    }

    /// Any frame addressed to this axis at `now` s: it feeds the watchdog, then acts
    /// (`command` is None for a frame the axis does not act on).
    pub fn receive(&mut self, now: f64, command: Option<Command>) {
        self.fed_at = now;
        match command {
            Some(Command::SetAxisState(s)) if s == axis_state::CLOSED_LOOP_CONTROL => {
                self.closed_loop = self.error == 0;
            }
            Some(Command::SetAxisState(_)) => self.closed_loop = false,
            Some(Command::SetControllerMode { control, .. }) => self.torque_mode = control == 1,
            Some(Command::SetInputTorque(t)) => self.torque_nm = f64::from(t),
            Some(Command::Estop) => {
                self.closed_loop = false;
                self.error |= error::ESTOP_REQUESTED;
            }
            Some(Command::ClearErrors) => self.error = 0,
            None => {}
        }
    }

    /// The watchdog check of the firmware's control loop, at `now` s.
    pub fn poll(&mut self, now: f64) {
        if let Some(timeout) = self.watchdog_s
            && self.closed_loop
            && now - self.fed_at > timeout
        {
            self.error |= error::WATCHDOG_TIMER_EXPIRED;
            self.closed_loop = false;
        }
    }

    /// The motor torque the axis applies, N·m: its setpoint in closed-loop torque control,
    /// else none.
    pub fn applied_torque_nm(&self) -> f64 {
        if self.driving() { self.torque_nm } else { 0.0 }
    }

    /// Whether the axis applies its torque setpoint.
    pub fn driving(&self) -> bool {
        self.closed_loop && self.torque_mode
    }

    /// The axis state a heartbeat reports.
    pub fn state(&self) -> u32 {
        if self.closed_loop { axis_state::CLOSED_LOOP_CONTROL } else { axis_state::IDLE }
    }

    /// The axis error bits a heartbeat reports.
    pub fn error(&self) -> u32 {
        self.error
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn driving_axis(watchdog_s: Option<f64>) -> Axis {
        let mut a = Axis::new(watchdog_s);
        a.receive(0.0, Some(Command::SetControllerMode { control: 1, input: 1 }));
        a.receive(0.0, Some(Command::SetAxisState(axis_state::CLOSED_LOOP_CONTROL)));
        a.receive(0.0, Some(Command::SetInputTorque(2.0)));
        a
    }

    #[test]
    fn a_fed_watchdog_keeps_the_axis_driving() {
        let mut a = driving_axis(Some(0.1));
        for k in 1..100 {
            let t = f64::from(k) * 0.05;
            // Frames the axis does not act on (remote polls, unknown commands) feed it too.
            a.receive(t, if k % 2 == 0 { Some(Command::SetInputTorque(2.0)) } else { None });
            a.poll(t + 0.01);
            assert!(a.driving(), "at {t} s");
        }
        assert_eq!(a.applied_torque_nm(), 2.0);
    }

    #[test]
    fn a_starved_watchdog_latches_and_idles_until_cleared_and_closed_loop() {
        let mut a = driving_axis(Some(0.1));
        a.poll(0.1);
        assert!(a.driving(), "exactly the timeout is not yet expiry");
        a.poll(0.1001);
        assert!(!a.driving());
        assert_eq!(a.applied_torque_nm(), 0.0);
        assert_eq!(a.error(), error::WATCHDOG_TIMER_EXPIRED);
        assert_eq!(a.state(), axis_state::IDLE);
        // Torque setpoints alone do not bring it back; closed loop is refused while latched.
        a.receive(0.2, Some(Command::SetInputTorque(3.0)));
        a.receive(0.2, Some(Command::SetAxisState(axis_state::CLOSED_LOOP_CONTROL)));
        assert!(!a.driving() && a.applied_torque_nm() == 0.0);
        a.receive(0.3, Some(Command::ClearErrors));
        assert!(!a.driving(), "cleared, still idle");
        a.receive(0.3, Some(Command::SetAxisState(axis_state::CLOSED_LOOP_CONTROL)));
        assert_eq!(a.applied_torque_nm(), 3.0);
    }

    #[test]
    fn a_disabled_watchdog_never_expires_and_an_idle_axis_never_trips() {
        let mut a = driving_axis(None);
        a.poll(1e6);
        assert!(a.driving());
        let mut idle = Axis::new(Some(0.1));
        idle.poll(10.0);
        assert_eq!(idle.error(), 0, "the watchdog only runs in closed loop");
    }

    #[test]
    fn estop_latches_like_the_firmware() {
        let mut a = driving_axis(Some(0.1));
        a.receive(0.05, Some(Command::Estop));
        assert_eq!((a.driving(), a.error()), (false, error::ESTOP_REQUESTED));
    }
}
