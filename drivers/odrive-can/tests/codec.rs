//! Byte-exact fixtures of the ODrive CAN Simple frames we send and decode.

#![allow(clippy::unwrap_used)] // tests fail loudly

use embedded_can::{ExtendedId, Frame, Id, StandardId};
use socketcan::CanFrame;
use ugv_odrive_can::odrive::{Command, ODrive, decode_command};
use ugv_odrive_can::{AxisFeedback, DecodeError, DriveProtocol};

fn raw(f: &CanFrame) -> (u16, Vec<u8>) {
    let Id::Standard(id) = f.id() else { panic!("standard id") };
    (id.as_raw(), f.data().to_vec())
}

fn data(id: u16, bytes: &[u8]) -> CanFrame {
    CanFrame::new(StandardId::new(id).unwrap(), bytes).unwrap()
}

#[test]
fn frames_we_send_match_the_protocol_byte_for_byte() {
    let p = ODrive;
    assert_eq!(raw(&p.torque::<CanFrame>(0, 2.5)), (0x00E, vec![0x00, 0x00, 0x20, 0x40]));
    assert_eq!(raw(&p.torque::<CanFrame>(1, -1.0)), (0x02E, vec![0x00, 0x00, 0x80, 0xBF]));
    let [mode, state] = p.enable::<CanFrame>(1);
    assert_eq!(raw(&mode), (0x02B, vec![1, 0, 0, 0, 1, 0, 0, 0]));
    assert_eq!(raw(&state), (0x027, vec![8, 0, 0, 0]));
    assert_eq!(raw(&p.disable::<CanFrame>(0)), (0x007, vec![1, 0, 0, 0]));
    assert_eq!(raw(&p.estop::<CanFrame>(1)), (0x022, vec![]));
    assert_eq!(raw(&p.clear_errors::<CanFrame>(0)), (0x018, vec![]));
    assert_eq!(
        raw(&ODrive::heartbeat::<CanFrame>(3, 0x8000_0001, 8)),
        (0x061, vec![1, 0, 0, 0x80, 8, 0, 0, 0])
    );
    assert_eq!(
        raw(&ODrive::encoder_estimates::<CanFrame>(0, 1.5, -0.25)),
        (0x009, vec![0x00, 0x00, 0xC0, 0x3F, 0x00, 0x00, 0x80, 0xBE])
    );
}

#[test]
fn feedback_decodes_and_bad_frames_are_classified() {
    let p = ODrive;
    assert_eq!(
        p.decode(&data(0x021, &[0, 0, 0, 0, 8, 0, 0, 0])),
        Ok(AxisFeedback::Status { node: 1, error: 0, enabled: true, watchdog_expired: false })
    );
    assert_eq!(
        p.decode(&data(0x001, &[0x40, 0, 0, 0, 1, 0, 0, 0])),
        Ok(AxisFeedback::Status { node: 0, error: 0x40, enabled: false, watchdog_expired: false })
    );
    assert_eq!(
        p.decode(&data(0x001, &[0x00, 0x08, 0, 0, 1, 0, 0, 0])),
        Ok(AxisFeedback::Status { node: 0, error: 0x800, enabled: false, watchdog_expired: true })
    );
    assert_eq!(
        p.decode(&data(0x009, &[0x00, 0x00, 0xC0, 0x3F, 0x00, 0x00, 0x80, 0xBE])),
        Ok(AxisFeedback::Motion { node: 0, pos_rev: 1.5, vel_rev_s: -0.25 })
    );
    assert_eq!(
        p.decode(&data(0x021, &[0, 0, 0, 0])),
        Err(DecodeError::WrongLength { node: 1, cmd: 1, expected: 8, got: 4 })
    );
    assert_eq!(
        p.decode(&data(0x03F, &[])),
        Err(DecodeError::UnknownCommand { node: 1, cmd: 0x1F })
    );
    assert_eq!(
        p.decode(&data(0x02E, &[0, 0, 0, 0])),
        Err(DecodeError::NotFeedback { node: 1, cmd: 0x0E })
    );
    // NaN, infinite or absurd encoder values never reach odometry.
    for (pos, vel) in [(0.0, f32::NAN), (f32::INFINITY, 1.0), (0.0, -1e4), (f32::NAN, 0.0)] {
        let f = ODrive::encoder_estimates::<CanFrame>(1, pos, vel);
        assert_eq!(p.decode(&f), Err(DecodeError::BadValue { node: 1, cmd: 0x09 }), "{pos} {vel}");
    }
    let fastest = ODrive::encoder_estimates::<CanFrame>(1, 0.0, -1000.0);
    assert!(matches!(p.decode(&fastest), Ok(AxisFeedback::Motion { .. })));
    let ext = CanFrame::new(ExtendedId::new(0x021).unwrap(), &[0; 8]).unwrap();
    assert_eq!(p.decode(&ext), Err(DecodeError::NotStandardData));
    let rtr = CanFrame::new_remote(StandardId::new(0x009).unwrap(), 8).unwrap();
    assert_eq!(p.decode(&rtr), Err(DecodeError::NotStandardData));
}

#[test]
fn commands_round_trip_through_the_drive_side_decoder() {
    let p = ODrive;
    for node in [0u8, 1, 63] {
        for t in [0.0f32, 1.25, -37.5, f32::MAX] {
            assert_eq!(
                decode_command(&p.torque::<CanFrame>(node, t)),
                Ok((node, Command::SetInputTorque(t)))
            );
        }
        let [mode, state] = p.enable::<CanFrame>(node);
        assert_eq!(
            decode_command(&mode),
            Ok((node, Command::SetControllerMode { control: 1, input: 1 }))
        );
        assert_eq!(decode_command(&state), Ok((node, Command::SetAxisState(8))));
        assert_eq!(decode_command(&p.estop::<CanFrame>(node)), Ok((node, Command::Estop)));
    }
    assert_eq!(
        decode_command(&data(0x00E, &[0, 0])),
        Err(DecodeError::WrongLength { node: 0, cmd: 0x0E, expected: 4, got: 2 })
    );
}
