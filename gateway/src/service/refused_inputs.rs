//! How many inputs each door refused (`ugv_refused_inputs_total{door}` in `/metrics`): a
//! message that did not decode, a value out of range, a payload over its limit, or a request
//! the rover cannot take now. Each is answered in its protocol's words (a JSON error, a
//! COMMAND_ACK or MISSION_ACK, the PARAM_VALUE in force) and counted here, once.

use std::sync::atomic::{AtomicU64, Ordering};

/// Where an input came in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Door {
    /// An HTTP request (answered 4xx).
    Http,
    /// A frame of a teleop WebSocket session.
    Teleop,
    /// A put or query on a `ugv/<id>/…` key.
    Zenoh,
    /// A ROS 2 message on a topic we subscribe to.
    Ros2,
    /// A message on the ground-station MAVLink link.
    GroundStation,
}

impl Door {
    /// Every door, in the order `/metrics` lists them.
    pub const ALL: [Door; 5] =
        [Door::Http, Door::Teleop, Door::Zenoh, Door::Ros2, Door::GroundStation];

    /// Its label in `/metrics`.
    pub fn label(self) -> &'static str {
        match self {
            Door::Http => "http",
            Door::Teleop => "teleop",
            Door::Zenoh => "zenoh",
            Door::Ros2 => "ros2",
            Door::GroundStation => "ground_station",
        }
    }
}

/// The refusals of each door so far.
#[derive(Debug, Default)]
pub struct RefusedInputs([AtomicU64; 5]);

impl RefusedInputs {
    /// One more refusal at `door`.
    pub fn count(&self, door: Door) {
        self.0[door as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// The refusals at `door` so far.
    pub fn get(&self, door: Door) -> u64 {
        self.0[door as usize].load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_door_counts_its_own() {
        let r = RefusedInputs::default();
        r.count(Door::Zenoh);
        r.count(Door::Zenoh);
        r.count(Door::GroundStation);
        let counts: Vec<u64> = Door::ALL.iter().map(|&d| r.get(d)).collect();
        assert_eq!(counts, [0, 0, 2, 0, 1]);
    }
}
