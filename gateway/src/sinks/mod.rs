//! Observers of the telemetry hub that never command: MCAP recording (with the raw CAN or
//! MAVLink traffic as JSON), Foxglove live, systemd's readiness and watchdog, and the log's
//! budget.

pub mod foxglove;
pub mod log_budget;
pub mod recording;
pub mod schemas;
pub mod systemd;
pub mod wire_json;
