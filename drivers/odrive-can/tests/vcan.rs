//! The codec on real kernel SocketCAN (vcan0), against can-utils as third-party peers.
//! Run by `tests/vcan/run.sh` (natively, or inside a QEMU VM on kernels without vcan), which
//! sets `UGV_VCAN`; plain `cargo test` skips these as ignored.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use embedded_can::Frame;
use socketcan::{CanFrame, CanSocket, Socket};
use ugv_odrive_can::odrive::{Command as DriveCommand, ODrive, decode_command};
use ugv_odrive_can::{AxisFeedback, DriveProtocol};

fn iface() -> String {
    std::env::var("UGV_VCAN")
        .expect("UGV_VCAN names the virtual CAN interface (tests/vcan/run.sh sets it)")
}

fn open() -> CanSocket {
    let s = CanSocket::open(&iface()).unwrap();
    s.set_read_timeout(Duration::from_millis(200)).unwrap();
    s
}

/// Reads frames until `n` decoded commands arrived or 2 s passed.
fn commands(s: &CanSocket, n: usize) -> Vec<(u8, DriveCommand)> {
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < deadline {
        if let Ok(c) = s.read_frame().map_err(drop).and_then(|f| decode_command(&f).map_err(drop)) {
            got.push(c);
        }
    }
    got
}

#[test]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
fn our_frames_cross_the_kernel_bus_intact() {
    let (tx, rx) = (open(), open());
    let p = ODrive;
    let [mode, state] = p.enable::<CanFrame>(1);
    for f in [mode, state, p.torque(0, 3.5), p.torque(1, -2.0), p.estop(0)] {
        tx.write_frame(&f).unwrap();
    }
    let got = commands(&rx, 5);
    assert_eq!(
        got,
        vec![
            (1, DriveCommand::SetControllerMode { control: 1, input: 1 }),
            (1, DriveCommand::SetAxisState(8)),
            (0, DriveCommand::SetInputTorque(3.5)),
            (1, DriveCommand::SetInputTorque(-2.0)),
            (0, DriveCommand::Estop),
        ]
    );
    // Feedback the way a drive sends it decodes on the other side.
    tx.write_frame(&ODrive::encoder_estimates::<CanFrame>(1, 2.0, 0.5)).unwrap();
    let f = rx.read_frame().unwrap();
    assert_eq!(p.decode(&f), Ok(AxisFeedback::Motion { node: 1, pos_rev: 2.0, vel_rev_s: 0.5 }));
}

#[test]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
fn a_candump_capture_decodes_to_the_commanded_torques() {
    let mut dump = Command::new("candump")
        .args(["-L", "-r", "8388608", &iface()])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let tx = open();
    let p = ODrive;
    let torques: Vec<f32> = (0..50).map(|k| (k as f32 - 25.0) * 0.37).collect();
    for (k, t) in torques.iter().enumerate() {
        tx.write_frame(&p.torque::<CanFrame>((k % 2) as u8, *t)).unwrap();
    }
    std::thread::sleep(Duration::from_millis(300));
    dump.kill().unwrap();
    let out = dump.wait_with_output().unwrap();
    // candump -L lines: "(1700000000.123456) vcan0 00E#00002040"
    let captured: Vec<(u8, DriveCommand)> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2))
        .map(|frame| {
            let (id, hex) = frame.split_once('#').unwrap();
            let id = embedded_can::StandardId::new(u16::from_str_radix(id, 16).unwrap()).unwrap();
            let bytes: Vec<u8> = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                .collect();
            decode_command(&CanFrame::new(id, &bytes).unwrap()).unwrap()
        })
        .collect();
    let want: Vec<(u8, DriveCommand)> = torques
        .iter()
        .enumerate()
        .map(|(k, t)| ((k % 2) as u8, DriveCommand::SetInputTorque(*t)))
        .collect();
    assert_eq!(captured, want);
}

#[test]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
fn an_estop_sent_with_cansend_is_recognised() {
    let rx = open();
    let status = Command::new("cansend").args([&iface(), "022#"]).status().unwrap();
    assert!(status.success());
    assert_eq!(commands(&rx, 1), vec![(1, DriveCommand::Estop)]);
}

#[test]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
fn a_cangen_flood_of_junk_neither_breaks_decoding_nor_hides_our_frames() {
    let rx = open();
    let tx = open();
    let mut flood =
        Command::new("cangen").args([&iface(), "-g", "0.25", "-n", "4000"]).spawn().unwrap();
    let p = ODrive;
    let (mut ours, mut junk, mut decoded) = (0, 0, 0);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut sent = 0;
    while Instant::now() < deadline && (flood.try_wait().unwrap().is_none() || ours < sent) {
        if sent < 100 {
            tx.write_frame(&p.torque::<CanFrame>(0, 42.0)).unwrap();
            sent += 1;
        }
        if let Ok(f) = rx.read_frame() {
            match decode_command(&f) {
                Ok((0, DriveCommand::SetInputTorque(t)))
                    if t == 42.0 && f.data() == [0, 0, 0x28, 0x42] =>
                {
                    ours += 1
                }
                Ok(_) => decoded += 1,
                Err(_) => junk += 1,
            }
        }
    }
    flood.wait().unwrap();
    assert_eq!(ours, sent, "every frame of ours arrived through the flood");
    assert!(junk + decoded > 1000, "the flood reached us: {junk} junk, {decoded} other");
    println!("flood: {ours} ours, {junk} junk, {decoded} decodable other frames");
}
