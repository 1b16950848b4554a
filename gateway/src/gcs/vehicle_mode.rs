//! The vehicle modes a ground station sees, with ArduPilot Rover's `custom_mode` numbers so
//! that MAVProxy and QGroundControl name them (HEARTBEAT autopilot ARDUPILOTMEGA, type
//! GROUND_ROVER): HOLD (4) holds position, AUTO (10) follows the uploaded mission, RTL (11)
//! drives back to home, GUIDED (15) is whatever HTTP, Zenoh or teleop commands. A ground
//! station selects one; an HTTP or Zenoh trajectory shows as GUIDED while it runs.

/// A mode of the ground-station link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleMode {
    /// Hold position (a controlled stop when entered while moving).
    Hold = 4,
    /// Follow the mission.
    Auto = 10,
    /// Return to home.
    Rtl = 11,
    /// Follow HTTP, Zenoh or teleop commands.
    Guided = 15,
}

impl VehicleMode {
    /// The mode of an ArduPilot Rover `custom_mode`, when we have it.
    pub fn from_custom(custom_mode: u32) -> Option<Self> {
        match custom_mode {
            4 => Some(VehicleMode::Hold),
            10 => Some(VehicleMode::Auto),
            11 => Some(VehicleMode::Rtl),
            15 => Some(VehicleMode::Guided),
            _ => None,
        }
    }
}

/// What the link's trajectories are, to tell which mode the active one belongs to.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ours {
    /// The mission's trajectory id.
    pub mission: Option<u64>,
    /// The return-to-home trajectory id.
    pub rtl: Option<u64>,
}

/// The mode to report: the selected one, unless a trajectory that is not the link's own
/// (HTTP, Zenoh) is active, which is GUIDED.
pub fn displayed(selected: VehicleMode, active_trajectory: u64, ours: Ours) -> VehicleMode {
    let own = |id: Option<u64>| id == Some(active_trajectory);
    if active_trajectory != 0 && !own(ours.mission) && !own(ours.rtl) {
        VehicleMode::Guided
    } else {
        selected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_modes_are_ardupilot_rovers() {
        for m in [VehicleMode::Hold, VehicleMode::Auto, VehicleMode::Rtl, VehicleMode::Guided] {
            assert_eq!(VehicleMode::from_custom(m as u32), Some(m));
        }
        assert_eq!(VehicleMode::from_custom(0), None, "MANUAL is not ours");
        assert_eq!(VehicleMode::from_custom(3), None, "STEERING is not ours");
    }

    #[test]
    fn an_http_trajectory_shows_as_guided_and_ours_as_selected() {
        let ours = Ours { mission: Some(7), rtl: Some(9) };
        assert_eq!(displayed(VehicleMode::Auto, 7, ours), VehicleMode::Auto);
        assert_eq!(displayed(VehicleMode::Rtl, 9, ours), VehicleMode::Rtl);
        assert_eq!(displayed(VehicleMode::Auto, 8, ours), VehicleMode::Guided);
        assert_eq!(displayed(VehicleMode::Hold, 0, ours), VehicleMode::Hold);
    }
}
