//! MAVLink for the rover gateway: the back end that drives a rover behind an autopilot
//! ([`backend`]), the ground-station mission link ([`mission`]), and a sim rover that
//! integrates the core's plant of eq. (1) behind a MAVLink face ([`rover`]). Frames are
//! converted in one place ([`frames`]); setpoint encodings are the output profiles
//! ([`profile`]); connection strings, ids and signing are the [`link`]; vehicle timestamps
//! are mapped onto ours by the [`clock`].

pub mod backend;
pub mod clock;
pub mod frames;
pub mod link;
pub mod mission;
pub mod profile;
pub mod rover;
pub mod streams;

pub use backend::{LinkStatus, MavlinkBackend, MavlinkSettings};
pub use link::{Link, LinkSettings, Signing};
pub use profile::{Profile, Setpoints};
