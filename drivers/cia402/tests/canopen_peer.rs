//! The Python `canopen` package (PyPI), a third-party CANopen stack, loads the EDS we ship
//! (`drivers/cia402/ugv-cia402.eds`), takes its PDO mapping from it and decodes a candump
//! capture of the frames we encode — NMT, SDO downloads and uploads with an abort, SYNC, the
//! PDOs, an EMCY, a heartbeat — to the values we encoded (`tests/can/canopen_decode.py`).
//!
//! Needs the Python peers: `tests/run.sh` installs them in `target/pyenv`; elsewhere set
//! `UGV_PYTHON` to an interpreter with `canopen` installed.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::{Value, json};
use socketcan::{CanFrame, EmbeddedFrame, Frame};
use ugv_cia402::emcy::{Emcy, code};
use ugv_cia402::nmt::{NmtCommand, NmtState};
use ugv_cia402::objects;
use ugv_cia402::pdo::{Rpdo1, Tpdo1, Tpdo2, sync};
use ugv_cia402::power::{ControlCommand, PowerState};
use ugv_cia402::sdo::{SdoAbort, SdoRequest, SdoResponse};

fn workspace() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `frames` as candump -L prints them, a millisecond apart.
fn candump(frames: &[CanFrame]) -> String {
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let hex: String = f.data().iter().map(|b| format!("{b:02X}")).collect();
            format!("(1765800000.{:06}) vcan0 {:03X}#{hex}\n", i * 1000, f.raw_id())
        })
        .collect()
}

#[test]
fn canopen_decodes_our_frames_with_our_eds_to_the_same_values() {
    const NODE: u8 = 3;
    let enabled = PowerState::OperationEnabled.statusword();
    let frames: Vec<CanFrame> = vec![
        NmtCommand::EnterPreOperational.frame(NODE),
        SdoRequest::download(objects::MODES_OF_OPERATION, 10, 1).frame(NODE),
        SdoResponse::Downloaded { object: objects::MODES_OF_OPERATION }.frame(NODE),
        SdoRequest::download(objects::CONSUMER_HEARTBEAT, 0x7F << 16 | 300, 4).frame(NODE),
        SdoRequest::download(objects::PRODUCER_HEARTBEAT, 100, 2).frame(NODE),
        SdoRequest::Upload { object: objects::RATED_TORQUE }.frame(NODE),
        SdoResponse::Uploaded {
            object: objects::RATED_TORQUE,
            data: 20_000u32.to_le_bytes(),
            len: 4,
        }
        .frame(NODE),
        SdoResponse::Aborted { object: objects::STATUSWORD, code: SdoAbort::ReadOnly.code() }
            .frame(NODE),
        NmtCommand::Start.frame(NODE),
        sync(),
        Rpdo1 { controlword: ControlCommand::EnableOperation.controlword(), target_torque: -125 }
            .frame(NODE),
        Tpdo1 { statusword: enabled, torque_actual: 250, velocity_actual: -65_536 }.frame(NODE),
        Tpdo2 { position_actual: 123_456 }.frame(NODE),
        Emcy { code: code::HEARTBEAT, register: 0x11, specific: [0; 5] }.frame(NODE),
        NmtState::Operational.heartbeat(NODE),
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
        .arg(workspace().join("tests/can/canopen_decode.py"))
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("ugv-cia402.eds"))
        .arg(NODE.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(candump(&frames).as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "canopen_decode.py: {}", String::from_utf8_lossy(&out.stderr));
    let decoded: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let sdo = |direction: &str, index: u16, sub: u8, name: &str, what: (&str, Value)| {
        let mut v = json!({"kind": "sdo", "direction": direction, "node": NODE, "index": index,
                           "subindex": sub, "name": name});
        v[what.0] = what.1;
        v
    };
    let expected = vec![
        json!({"kind": "nmt", "command": 0x80, "node": NODE}),
        sdo("request", 0x6060, 0, "Modes of operation", ("value", json!(10))),
        sdo("response", 0x6060, 0, "Modes of operation", ("ack", json!("downloaded"))),
        sdo("request", 0x1016, 1, "Consumer heartbeat time 1", ("value", json!(0x7F << 16 | 300))),
        sdo("request", 0x1017, 0, "Producer heartbeat time", ("value", json!(100))),
        sdo("request", 0x6076, 0, "Motor rated torque", ("ack", json!("upload"))),
        sdo("response", 0x6076, 0, "Motor rated torque", ("value", json!(20_000))),
        sdo("response", 0x6041, 0, "Statusword", ("abort", json!(0x0601_0002))),
        json!({"kind": "nmt", "command": 0x01, "node": NODE}),
        json!({"kind": "sync"}),
        json!({"kind": "rpdo", "node": NODE, "cob_id": 0x203, "name": "RxPDO1_node3",
               "values": {"Controlword": 0x000F, "Target torque": -125}}),
        json!({"kind": "tpdo", "node": NODE, "cob_id": 0x183, "name": "TxPDO1_node3",
               "values": {"Statusword": enabled, "Torque actual value": 250,
                          "Velocity actual value": -65_536}}),
        json!({"kind": "tpdo", "node": NODE, "cob_id": 0x283, "name": "TxPDO2_node3",
               "values": {"Position actual value": 123_456}}),
        json!({"kind": "emcy", "node": NODE, "code": 0x8130, "register": 0x11,
               "description": "Monitoring"}),
        json!({"kind": "heartbeat", "node": NODE, "state": 0x05}),
    ];
    for (i, (got, want)) in decoded.iter().zip(&expected).enumerate() {
        assert_eq!(got, want, "frame {i}");
    }
    assert_eq!(decoded.len(), expected.len());
}
