//! `ugv-gateway`: the rover gateway. Trajectories arrive over HTTP, Zenoh (also as a ROS 2
//! node) and a MAVLink ground station; a dedicated control thread runs the dual-loop adaptive
//! law of `ugv-control` on the newest state of a vehicle back end; a supervisor limits,
//! watches and latches; telemetry fans out to subscribers. This crate is the only place that
//! wires the parts together.
//!
//! Its rooms, each allowed to import only those listed before it (`gateway/tests/layers.rs`
//! checks this): [`core`] and [`ros2_wire`] (each only itself), [`config`], [`service`], then
//! the adapters [`http`], [`zenoh`], [`gcs`] and the [`sinks`], none of which imports another.
//! `main.rs` composes them.

pub mod config;
pub mod core;
pub mod gcs;
pub mod http;
pub mod ros2_wire;
pub mod service;
pub mod sinks;
pub mod zenoh;
