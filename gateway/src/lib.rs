//! `ugv-gateway`: the rover gateway. Trajectories arrive over HTTP; a dedicated control
//! thread runs the dual-loop adaptive law of `ugv-control` on the newest state of a vehicle
//! back end; a supervisor limits, watches and latches; telemetry fans out to subscribers.
//! This crate is the only place that wires the parts together.

pub mod api_error;
pub mod config;
pub mod dashboard;
pub mod decimation;
pub mod divergence;
pub mod envelope;
pub mod events;
pub mod foxglove_live;
pub mod gcs_params;
pub mod gcs_telemetry;
pub mod ground_station;
pub mod handoff;
pub mod http;
pub mod http_guard;
pub mod http_server;
pub mod openapi;
pub mod params;
pub mod plan_path;
pub mod recording;
pub mod ros2;
pub mod runtime;
pub mod service;
pub mod supervisor;
pub mod systemd;
pub mod telemetry;
pub mod vehicle_mode;
pub mod wire_json;
pub mod zenoh_link;
