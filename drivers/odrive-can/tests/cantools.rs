//! cantools (PyPI), a third-party DBC decoder, decodes the frames we encode to the values we
//! encoded, with the DBC file we ship (`drivers/odrive-can/odrive.dbc`).
//!
//! Needs the Python peers: `tests/run.sh` installs them in `target/pyenv`; elsewhere set
//! `UGV_PYTHON` to an interpreter with `cantools` installed.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use embedded_can::{Frame, Id};
use socketcan::CanFrame;
use ugv_odrive_can::DriveProtocol;
use ugv_odrive_can::odrive::ODrive;

fn workspace() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn truth(id: u16, a: f32, b: f32) -> CanFrame {
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&a.to_le_bytes());
    d[4..].copy_from_slice(&b.to_le_bytes());
    CanFrame::new(embedded_can::StandardId::new(id).unwrap(), &d).unwrap()
}

#[test]
fn cantools_decodes_our_frames_to_the_same_values() {
    let p = ODrive;
    let [mode, state] = p.enable::<CanFrame>(1);
    let frames: Vec<(CanFrame, &str, serde_json::Value)> = vec![
        (p.torque(0, 2.5), "Set_Input_Torque_0", serde_json::json!({"Input_Torque": 2.5})),
        (p.torque(1, -12.25), "Set_Input_Torque_1", serde_json::json!({"Input_Torque": -12.25})),
        (mode, "Set_Controller_Mode_1", serde_json::json!({"Control_Mode": 1, "Input_Mode": 1})),
        (state, "Set_Axis_State_1", serde_json::json!({"Axis_Requested_State": 8})),
        (p.disable(0), "Set_Axis_State_0", serde_json::json!({"Axis_Requested_State": 1})),
        (
            ODrive::heartbeat(1, 0x0000_0040, 8),
            "Heartbeat_1",
            serde_json::json!({"Axis_Error": 64, "Axis_State": 8}),
        ),
        (
            ODrive::encoder_estimates(0, 3.75, -0.5),
            "Get_Encoder_Estimates_0",
            serde_json::json!({"Pos_Estimate": 3.75, "Vel_Estimate": -0.5}),
        ),
        // The plant's debug ground truth, laid out as ugv-plant sends it (two f32).
        (truth(0x7F0, 1.5, -2.25), "Truth_XY", serde_json::json!({"X": 1.5, "Y": -2.25})),
        (truth(0x7F1, 0.5, 0.75), "Truth_Theta_V", serde_json::json!({"Theta": 0.5, "V": 0.75})),
    ];
    let python = std::env::var_os("UGV_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"));
    assert!(
        python.exists(),
        "no Python peer at {}: run tests/run.sh or set UGV_PYTHON",
        python.display()
    );
    let mut child = Command::new(python)
        .arg(workspace().join("tests/can/decode.py"))
        .arg(workspace().join("drivers/odrive-can/odrive.dbc"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    {
        let stdin = child.stdin.as_mut().unwrap();
        for (f, _, _) in &frames {
            let Id::Standard(id) = f.id() else { panic!() };
            let hex: String = f.data().iter().map(|b| format!("{b:02x}")).collect();
            writeln!(stdin, "{}", serde_json::json!({"id": id.as_raw(), "data": hex})).unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let decoded: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(decoded.len(), frames.len());
    for ((_, name, signals), got) in frames.iter().zip(&decoded) {
        assert_eq!(got["name"], *name);
        assert_eq!(got["signals"], *signals, "{name}");
    }
}
