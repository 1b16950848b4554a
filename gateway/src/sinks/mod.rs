//! Observers of the telemetry hub that never command: MCAP recording (with the raw CAN or
//! MAVLink traffic as JSON), Foxglove live, and systemd's readiness and watchdog.

pub mod foxglove;
pub mod recording;
pub mod schemas;
pub mod systemd;
pub mod wire_json;
