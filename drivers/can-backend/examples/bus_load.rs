//! Bus load of the two drive protocols at a control rate, from the frames their codecs
//! build: ODrive CAN Simple (two Set_Input_Torque and two Get_Encoder_Estimates per tick,
//! heartbeats at 10 Hz) against CiA 402 over CANopen (SYNC, two RPDO1 and two TPDO1 per tick,
//! TPDO2 every tenth, our heartbeat at 20 Hz and the drives' at 10 Hz). Each classical frame
//! with an 11-bit id costs 44 + 8·DLC bits plus 3 bits of interframe space, and at worst
//! one stuff bit per four of the 34 + 8·DLC stuffed bits.
//!
//!     cargo run -p ugv-can-backend --example bus_load

use socketcan::{CanFrame, EmbeddedFrame};
use ugv_cia402::nmt::NmtState;
use ugv_cia402::pdo::{self, Rpdo1, Tpdo1, Tpdo2};
use ugv_odrive_can::DriveProtocol;
use ugv_odrive_can::odrive::ODrive;

/// Worst-case bits on the wire of one frame.
fn bits(f: &CanFrame) -> f64 {
    let dlc = f.data().len() as f64;
    let stuffed = 34.0 + 8.0 * dlc;
    47.0 + 8.0 * dlc + ((stuffed - 1.0) / 4.0).floor()
}

/// Bits per second of `per_tick` frames at `rate_hz` plus `periodic` (frame, Hz).
fn load(per_tick: &[CanFrame], periodic: &[(CanFrame, f64)], rate_hz: f64) -> (f64, f64) {
    let frames = per_tick.len() as f64 * rate_hz + periodic.iter().map(|p| p.1).sum::<f64>();
    let bps = per_tick.iter().map(bits).sum::<f64>() * rate_hz
        + periodic.iter().map(|(f, hz)| bits(f) * hz).sum::<f64>();
    (frames, bps)
}

fn main() {
    let odrive_tick: Vec<CanFrame> = [1, 0]
        .into_iter()
        .flat_map(|n| [ODrive.torque(n, 1.0), ODrive::encoder_estimates(n, 0.0, 1.0)])
        .collect();
    let odrive_periodic: Vec<(CanFrame, f64)> =
        [1, 0].into_iter().map(|n| (ODrive::heartbeat(n, 0, 8), 10.0)).collect();
    let rpdo = Rpdo1 { controlword: 0x000F, target_torque: 100 };
    let tpdo = Tpdo1 { statusword: 0x0237, torque_actual: 100, velocity_actual: 65_536 };
    let mut cia_tick: Vec<CanFrame> = vec![pdo::sync()];
    for n in [3, 4] {
        cia_tick.push(rpdo.frame(n));
        cia_tick.push(tpdo.frame(n));
    }
    println!("bus load (worst-case bit stuffing), per control rate:");
    for rate_hz in [500.0, 1000.0] {
        let mut cia_periodic: Vec<(CanFrame, f64)> = [3, 4]
            .into_iter()
            .map(|n| (Tpdo2 { position_actual: 1 }.frame(n), rate_hz / 10.0))
            .collect();
        cia_periodic.push((NmtState::Operational.heartbeat(127), 20.0));
        cia_periodic.extend([3, 4].into_iter().map(|n| (NmtState::Operational.heartbeat(n), 10.0)));
        for (name, tick, periodic) in [
            ("ODrive CAN Simple", &odrive_tick, &odrive_periodic),
            ("CiA 402 (CANopen)", &cia_tick, &cia_periodic),
        ] {
            let (frames, bps) = load(tick, periodic, rate_hz);
            println!(
                "  {rate_hz:>6.0} Hz  {name:<18} {:>2} frames/tick, {frames:>6.0} frames/s, {:>6.1} kbit/s: {:>5.1} % of 1 Mbit/s, {:>5.1} % of 500 kbit/s",
                tick.len(),
                bps / 1e3,
                bps / 1e6 * 100.0,
                bps / 5e5 * 100.0
            );
        }
    }
}
