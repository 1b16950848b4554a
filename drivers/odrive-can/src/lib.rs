//! Motor-drive protocols on CAN, sans-IO: frames in and out as `embedded-can` frames, no
//! socket. [`DriveProtocol`] is what the CAN back end drives; [`odrive`] implements it for
//! ODrive CAN Simple, and a second profile (CANopen CiA 402 cyclic torque) is a new file.
#![no_std]

pub mod odrive;
mod protocol;

pub use protocol::{AxisFeedback, DecodeError, DriveProtocol};
