//! The plant's two emulated drives, in the protocol `--protocol` names: ODrive axes
//! ([`Axis`], CAN Simple) or CiA 402 drives ([`EmulatedDrive`], CANopen). The main loop
//! hands them every frame and the time, reads the torques they apply, and tells them the
//! wheels' motion; what they send comes back through `out`.

use socketcan::CanFrame;
use ugv_cia402::emcy::code;
use ugv_cia402::emulated::EmulatedDrive;
use ugv_odrive_can::odrive::{ODrive, decode_command, split};

use crate::axis::Axis;

/// A debug frame (data: a node id) that makes that CiA 402 drive fault with an over-current
/// EMCY, for tests.
pub const INJECT_FAULT_ID: u16 = 0x7F3;

/// Two emulated drives (right, left).
pub enum Drives {
    /// ODrive axes: encoder estimates every loop, heartbeats at `heartbeat_hz`.
    Odrive { axes: [Axis; 2], nodes: [u8; 2], heartbeat_s: f64, next_heartbeat: f64 },
    /// CiA 402 drives: TPDOs on SYNC, heartbeats as configured over SDO.
    Cia402([EmulatedDrive; 2]),
}

impl Drives {
    /// Every frame from the bus at `now` s; returns whether it was a frame for us that we
    /// could not decode.
    pub fn receive(&mut self, now: f64, f: &CanFrame, out: &mut Vec<CanFrame>) -> bool {
        match self {
            Drives::Odrive { axes, nodes, .. } => {
                // Every standard frame for one of our nodes feeds that axis's watchdog.
                let embedded_can::Id::Standard(id) = embedded_can::Frame::id(f) else {
                    return false;
                };
                let Some(i) = nodes.iter().position(|&n| n == split(id).0) else { return false };
                let command = decode_command(f).map(|(_, c)| c);
                axes[i].receive(now, command.ok());
                command.is_err()
            }
            Drives::Cia402(drives) => {
                if let embedded_can::Id::Standard(id) = embedded_can::Frame::id(f)
                    && id.as_raw() == INJECT_FAULT_ID
                {
                    let node = embedded_can::Frame::data(f).first().copied();
                    for d in drives.iter_mut().filter(|d| Some(d.node()) == node) {
                        d.fault(code::OVER_CURRENT, &mut |f| out.push(f));
                    }
                    return false;
                }
                for d in drives.iter_mut() {
                    d.receive(now, f, &mut |f| out.push(f));
                }
                false
            }
        }
    }

    /// Time passes (watchdogs, heartbeat consumers, heartbeats).
    pub fn poll(&mut self, now: f64, out: &mut Vec<CanFrame>) {
        match self {
            Drives::Odrive { axes, nodes, heartbeat_s, next_heartbeat } => {
                for a in axes.iter_mut() {
                    a.poll(now);
                }
                if now >= *next_heartbeat {
                    for (a, &node) in axes.iter().zip(nodes.iter()) {
                        out.push(ODrive::heartbeat(node, a.error(), a.state() as u8));
                    }
                    *next_heartbeat += *heartbeat_s;
                }
            }
            Drives::Cia402(drives) => {
                for d in drives.iter_mut() {
                    d.poll(now, &mut |f| out.push(f));
                }
            }
        }
    }

    /// Whether both drives apply their torque (else the rover brakes).
    pub fn driving(&self) -> bool {
        match self {
            Drives::Odrive { axes, .. } => axes.iter().all(Axis::driving),
            Drives::Cia402(drives) => drives.iter().all(|d| d.power().torque_enabled()),
        }
    }

    /// The motor torque drive `i` applies, N·m.
    pub fn applied_torque_nm(&self, i: usize) -> f64 {
        match self {
            Drives::Odrive { axes, .. } => axes[i].applied_torque_nm(),
            Drives::Cia402(drives) => drives[i].applied_torque_nm(),
        }
    }

    /// Motor `i` turns at `rev_s` and stands at `pos_rev`: ODrive reports it at once, a
    /// CiA 402 drive at the next SYNC.
    pub fn motion(&mut self, i: usize, rev_s: f64, pos_rev: f64, out: &mut Vec<CanFrame>) {
        match self {
            Drives::Odrive { nodes, .. } => {
                out.push(ODrive::encoder_estimates(nodes[i], pos_rev as f32, rev_s as f32));
            }
            Drives::Cia402(drives) => drives[i].set_motion(rev_s, pos_rev),
        }
    }
}
