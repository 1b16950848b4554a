//! One emulated CiA 402 drive, sans-IO (frames and the time in seconds in, frames out
//! through a callback): what `ugv-plant --protocol cia402` runs twice, and what the
//! gateway's master is unit-tested against.
//!
//! It boots pre-operational and says so (boot-up heartbeat); serves expedited SDO for the
//! objects of `ugv-cia402.eds` (unknown ones abort with 0x0602 0000, read-only ones with
//! 0x0601 0002, a mapping changed while its PDO is enabled with 0x0800 0022); in
//! operational it takes RPDO1 (controlword 0x6040, target torque 0x6071) and answers each
//! SYNC with TPDO1 (and TPDO2 every tenth); it runs the CiA 402 power state machine and
//! applies torque only in Operation enabled with modes of operation 10; it produces its
//! heartbeat every 0x1017 ms and consumes the master's (0x1016:1): monitoring starts at the
//! first heartbeat heard, and a late one is a fault (EMCY 0x8130, torque off) — so a drive
//! whose master died stops on its own. An injected fault sends its EMCY and latches until a
//! fault reset.

use embedded_can::Frame;

use crate::cob;
use crate::emcy::{Emcy, code};
use crate::nmt::{NmtCommand, NmtState};
use crate::objects::{self, Object};
use crate::pdo::{self, Rpdo1, Tpdo1, Tpdo2};
use crate::power::{ControlCommand, PowerState};
use crate::sdo::{SdoAbort, SdoRequest, SdoResponse};

/// A PDO's configuration: COB-ID (bit 31: disabled), transmission type, mapping entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PdoConfig {
    cob_id: u32,
    transmission: u8,
    count: u8,
    entries: [u32; 4],
}

impl PdoConfig {
    fn enabled(&self) -> bool {
        self.cob_id & 0x8000_0000 == 0
    }

    fn maps(&self, expected: &[u32]) -> bool {
        usize::from(self.count) == expected.len() && self.entries[..expected.len()] == *expected
    }
}

/// The drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatedDrive {
    node: u8,
    nmt: NmtState,
    power: PowerState,
    previous_controlword: u16,
    target_torque: i16,
    mode: i8,
    /// Motor rated torque 0x6076, mN·m.
    pub rated_torque_mnm: u32,
    /// Encoder increments per motor revolution 0x608F:1.
    pub increments_per_rev: u32,
    producer_ms: u16,
    consumer: u32,
    /// The master's last heartbeat, s (monitoring starts with the first).
    master_heard: Option<f64>,
    next_heartbeat: f64,
    syncs: u32,
    pdos: [PdoConfig; 3],
    error_code: u16,
    velocity_rev_s: f64,
    position_rev: f64,
    booted: bool,
}

impl EmulatedDrive {
    /// A drive at `node`, powered up (its boot-up heartbeat goes out at the first poll).
    pub fn new(node: u8) -> Self {
        let pdo = |cob: u16, transmission: u8| PdoConfig {
            cob_id: u32::from(cob) + u32::from(node),
            transmission,
            count: 0,
            entries: [0; 4],
        };
        EmulatedDrive {
            node,
            nmt: NmtState::PreOperational,
            power: PowerState::SwitchOnDisabled,
            previous_controlword: 0,
            target_torque: 0,
            mode: 0,
            rated_torque_mnm: 20_000,
            increments_per_rev: 65_536,
            producer_ms: 0,
            consumer: 0,
            master_heard: None,
            next_heartbeat: 0.0,
            syncs: 0,
            pdos: [pdo(cob::RPDO1, 0xFF), pdo(cob::TPDO1, 0xFF), pdo(cob::TPDO2, 0xFF)],
            error_code: 0,
            velocity_rev_s: 0.0,
            position_rev: 0.0,
            booted: false,
        }
    }

    /// Its node id.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// Its NMT state.
    pub fn nmt(&self) -> NmtState {
        self.nmt
    }

    /// Its power state.
    pub fn power(&self) -> PowerState {
        self.power
    }

    /// The motor torque it applies, N·m (zero unless Operation enabled in torque mode).
    pub fn applied_torque_nm(&self) -> f64 {
        let on = self.power.torque_enabled()
            && self.mode == objects::CYCLIC_SYNCHRONOUS_TORQUE
            && self.nmt == NmtState::Operational;
        if on {
            f64::from(self.target_torque) * f64::from(self.rated_torque_mnm) / 1e6
        } else {
            0.0
        }
    }

    /// The motor's motion, as the plant integrates it.
    pub fn set_motion(&mut self, velocity_rev_s: f64, position_rev: f64) {
        (self.velocity_rev_s, self.position_rev) = (velocity_rev_s, position_rev);
    }

    /// A fault inside the drive (`code`, CiA 402 §8.2): torque off, EMCY out, latched until
    /// a fault reset.
    pub fn fault<F: Frame>(&mut self, code: u16, out: &mut impl FnMut(F)) {
        if matches!(self.power, PowerState::Fault) {
            return;
        }
        self.power = PowerState::Fault;
        self.error_code = code;
        let register = if code == code::HEARTBEAT { 0x11 } else { 0x01 };
        out(Emcy { code, register, specific: [0; 5] }.frame(self.node));
    }

    /// A frame from the bus at `now` s.
    pub fn receive<F: Frame>(&mut self, now: f64, f: &F, out: &mut impl FnMut(F)) {
        let Ok((id, data)) = crate::standard(f) else { return };
        let (function, node) = cob::split(id);
        match (function, node) {
            (cob::NMT, _) => {
                if let Ok((command, n)) = NmtCommand::decode(f)
                    && (n == 0 || n == self.node)
                {
                    self.nmt_command(command);
                }
            }
            (cob::SYNC, _) => self.sync(out),
            (cob::HEARTBEAT, n) if self.consumes(n) && !data.is_empty() => {
                self.master_heard = Some(now);
            }
            (cob::SDO_RX, n) if n == self.node => {
                if let Ok((_, request)) = SdoRequest::decode(f) {
                    out(self.sdo(request).frame(self.node));
                }
            }
            _ if self.nmt == NmtState::Operational
                && self.pdos[0].enabled()
                && u32::from(id) == self.pdos[0].cob_id & 0x7FF =>
            {
                if let Ok((_, r)) = Rpdo1::decode(f) {
                    self.rpdo(r);
                }
            }
            _ => {}
        }
    }

    /// Time passes: the boot-up message, the heartbeat, the heartbeat consumer.
    pub fn poll<F: Frame>(&mut self, now: f64, out: &mut impl FnMut(F)) {
        if !self.booted {
            self.booted = true;
            out(NmtState::BootUp.heartbeat(self.node));
        }
        if self.producer_ms > 0 && now >= self.next_heartbeat {
            out(self.nmt.heartbeat(self.node));
            self.next_heartbeat = now + f64::from(self.producer_ms) / 1e3;
        }
        let timeout_s = f64::from(self.consumer & 0xFFFF) / 1e3;
        if let Some(heard) = self.master_heard
            && timeout_s > 0.0
            && now - heard > timeout_s
        {
            self.master_heard = None;
            self.fault(code::HEARTBEAT, out);
        }
    }

    fn consumes(&self, node: u8) -> bool {
        self.consumer & 0xFFFF != 0 && (self.consumer >> 16 & 0x7F) as u8 == node
    }

    fn nmt_command(&mut self, command: NmtCommand) {
        self.nmt = match command {
            NmtCommand::Start => NmtState::Operational,
            NmtCommand::Stop => NmtState::Stopped,
            NmtCommand::EnterPreOperational => NmtState::PreOperational,
            NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                *self = EmulatedDrive {
                    nmt: NmtState::PreOperational,
                    ..EmulatedDrive::new(self.node)
                };
                return;
            }
        };
        if self.nmt != NmtState::Operational && self.power.torque_enabled() {
            // Leaving operational with the drive on: the PDOs stop, so does the torque.
            self.power = PowerState::SwitchOnDisabled;
        }
    }

    fn rpdo(&mut self, r: Rpdo1) {
        let command = ControlCommand::from_controlword(r.controlword, self.previous_controlword);
        self.previous_controlword = r.controlword;
        let before = self.power;
        self.power = self.power.after(command);
        if before == PowerState::Fault && self.power != PowerState::Fault {
            self.error_code = 0;
        }
        self.target_torque = if self.power.torque_enabled() { r.target_torque } else { 0 };
    }

    fn sync<F: Frame>(&mut self, out: &mut impl FnMut(F)) {
        if self.nmt != NmtState::Operational {
            return;
        }
        self.syncs = self.syncs.wrapping_add(1);
        let inc = f64::from(self.increments_per_rev);
        let [_, tpdo1, tpdo2] = self.pdos;
        let due = |p: &PdoConfig| {
            p.enabled()
                && p.transmission >= 1
                && p.transmission <= 240
                && self.syncs.is_multiple_of(u32::from(p.transmission))
        };
        if due(&tpdo1) && tpdo1.maps(&pdo::TPDO1_MAP) {
            let torque = self.applied_torque_nm() * 1e6 / f64::from(self.rated_torque_mnm.max(1));
            out(Tpdo1 {
                statusword: self.power.statusword(),
                torque_actual: torque.round() as i16,
                velocity_actual: (self.velocity_rev_s * inc).round() as i32,
            }
            .frame(self.node));
        }
        if due(&tpdo2) && tpdo2.maps(&pdo::TPDO2_MAP) {
            out(Tpdo2 { position_actual: (self.position_rev * inc).round() as i32 }
                .frame(self.node));
        }
    }

    fn sdo(&mut self, request: SdoRequest) -> SdoResponse {
        let (object, result) = match request {
            SdoRequest::Upload { object } => (
                object,
                self.read(object).map(|(v, len)| SdoResponse::Uploaded {
                    object,
                    data: v.to_le_bytes(),
                    len,
                }),
            ),
            SdoRequest::Download { object, data, len } => {
                let mut v = [0; 4];
                v[..usize::from(len.min(4))].copy_from_slice(&data[..usize::from(len.min(4))]);
                (
                    object,
                    self.write(object, u32::from_le_bytes(v))
                        .map(|()| SdoResponse::Downloaded { object }),
                )
            }
            SdoRequest::Abort { object, .. } => (object, Err(SdoAbort::General)),
        };
        result.unwrap_or_else(|abort| SdoResponse::Aborted { object, code: abort.code() })
    }

    fn pdo_index(index: u16) -> Option<(usize, bool)> {
        match index {
            0x1400 => Some((0, false)),
            0x1800 => Some((1, false)),
            0x1801 => Some((2, false)),
            0x1600 => Some((0, true)),
            0x1A00 => Some((1, true)),
            0x1A01 => Some((2, true)),
            _ => None,
        }
    }

    fn read(&self, object: Object) -> Result<(u32, u8), SdoAbort> {
        Ok(match object {
            (0x1000, 0) => (0x0002_0192, 4),
            (0x1001, 0) => (u32::from(self.error_code != 0), 1),
            o if o == objects::PRODUCER_HEARTBEAT => (u32::from(self.producer_ms), 2),
            o if o == objects::CONSUMER_HEARTBEAT => (self.consumer, 4),
            o if o == objects::ERROR_CODE => (u32::from(self.error_code), 2),
            o if o == objects::STATUSWORD => (u32::from(self.power.statusword()), 2),
            o if o == objects::MODES_OF_OPERATION || o == objects::MODES_OF_OPERATION_DISPLAY => {
                (self.mode as u8 as u32, 1)
            }
            o if o == objects::RATED_TORQUE => (self.rated_torque_mnm, 4),
            o if o == objects::ENCODER_INCREMENTS => (self.increments_per_rev, 4),
            (0x608F, 2) => (1, 4),
            (index, sub) => match Self::pdo_index(index) {
                Some((i, false)) => match sub {
                    1 => (self.pdos[i].cob_id, 4),
                    2 => (u32::from(self.pdos[i].transmission), 1),
                    _ => return Err(SdoAbort::NoSubIndex),
                },
                Some((i, true)) => match sub {
                    0 => (u32::from(self.pdos[i].count), 1),
                    1..=4 => (self.pdos[i].entries[usize::from(sub) - 1], 4),
                    _ => return Err(SdoAbort::NoSubIndex),
                },
                None => return Err(SdoAbort::NoObject),
            },
        })
    }

    fn write(&mut self, object: Object, value: u32) -> Result<(), SdoAbort> {
        let read_only = [
            objects::STATUSWORD,
            objects::ERROR_CODE,
            objects::ENCODER_INCREMENTS,
            objects::MODES_OF_OPERATION_DISPLAY,
            objects::ERROR_REGISTER,
        ];
        if read_only.contains(&object) || object.0 == 0x1000 {
            return Err(SdoAbort::ReadOnly);
        }
        match object {
            o if o == objects::PRODUCER_HEARTBEAT => self.producer_ms = value as u16,
            o if o == objects::CONSUMER_HEARTBEAT => {
                self.consumer = value;
                self.master_heard = None;
            }
            o if o == objects::MODES_OF_OPERATION => self.mode = value as u8 as i8,
            o if o == objects::RATED_TORQUE => self.rated_torque_mnm = value,
            (index, sub) => {
                let Some((i, mapping)) = Self::pdo_index(index) else {
                    return Err(SdoAbort::NoObject);
                };
                let p = &mut self.pdos[i];
                match (mapping, sub) {
                    (false, 1) => p.cob_id = value,
                    (false, 2) => p.transmission = value as u8,
                    (true, _) if p.enabled() => return Err(SdoAbort::DeviceState),
                    (true, 0) if value <= 4 => p.count = value as u8,
                    (true, 0) => return Err(SdoAbort::PdoTooLong),
                    (true, 1..=4) => p.entries[usize::from(sub) - 1] = value,
                    _ => return Err(SdoAbort::NoSubIndex),
                }
            }
        }
        Ok(())
    }
}
