//! The control core: the control thread and what it owns — the supervisor's modes and
//! rules, the vehicle envelope, the divergence detector, the operator failsafe, the handoff between the control
//! thread and everything else, and the tunable parameters' model. No tokio, axum, Zenoh or
//! MAVLink here, and no import from the rooms above (`gateway/tests/layers.rs`).

pub mod divergence;
pub mod envelope;
pub mod failsafe;
pub mod handoff;
pub mod refusal;
pub mod runtime;
pub mod supervisor;
pub mod tunables;
