//! The CiA 402 power state machine (CiA 402-2 §6.2, "drive control function"): the state a
//! drive reports in its statusword 0x6041, the device control commands of the controlword
//! 0x6040, the drive's transitions (numbered as in the standard) and which controlword takes
//! the master one step towards the state it wants.

/// A power state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PowerState {
    /// Initialising; no command taken.
    NotReadyToSwitchOn,
    /// Power stage off; the state after start-up and after a fault reset.
    SwitchOnDisabled,
    /// Ready: voltage may be applied.
    ReadyToSwitchOn,
    /// Power stage on, no torque.
    SwitchedOn,
    /// The drive follows its setpoints.
    OperationEnabled,
    /// Quick stop: torque to zero, held there.
    QuickStopActive,
    /// A fault was detected; the drive reacts (torque to zero).
    FaultReactionActive,
    /// Faulted; only a fault reset leaves it.
    Fault,
}

/// A device control command, as the controlword encodes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlCommand {
    /// 0x0006: → Ready to switch on (transitions 2, 6, 8).
    Shutdown,
    /// 0x0007: → Switched on (3), or Disable operation from Operation enabled (5).
    SwitchOn,
    /// 0x000F: → Operation enabled (4, 16; 3 + 4 from Ready to switch on).
    EnableOperation,
    /// 0x0000: → Switch on disabled (7, 9, 10, 12).
    DisableVoltage,
    /// 0x0002: → Quick stop active from Operation enabled (11), else Switch on disabled.
    QuickStop,
    /// 0x0080 (bit 7's rising edge): Fault → Switch on disabled (15).
    FaultReset,
}

/// Statusword bits.
pub mod status {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (the controlword is obeyed).
    pub const REMOTE: u16 = 1 << 9;
}

impl PowerState {
    /// The state a statusword reports (bits 0–3, 5 and 6).
    pub fn from_statusword(sw: u16) -> PowerState {
        match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => PowerState::NotReadyToSwitchOn,
            (0x40, _) => PowerState::SwitchOnDisabled,
            (0x0F, _) => PowerState::FaultReactionActive,
            (0x08, _) => PowerState::Fault,
            (_, 0x21) => PowerState::ReadyToSwitchOn,
            (_, 0x23) => PowerState::SwitchedOn,
            (_, 0x27) => PowerState::OperationEnabled,
            (_, 0x07) => PowerState::QuickStopActive,
            // Bit patterns the standard leaves undefined: treated as not ready.
            _ => PowerState::NotReadyToSwitchOn,
        }
    }

    /// The statusword of this state (with voltage enabled where the power stage may be on,
    /// and remote).
    pub fn statusword(self) -> u16 {
        let bits = match self {
            PowerState::NotReadyToSwitchOn => 0x00,
            PowerState::SwitchOnDisabled => 0x40,
            PowerState::ReadyToSwitchOn => 0x21 | status::VOLTAGE_ENABLED,
            PowerState::SwitchedOn => 0x23 | status::VOLTAGE_ENABLED,
            PowerState::OperationEnabled => 0x27 | status::VOLTAGE_ENABLED,
            PowerState::QuickStopActive => 0x07 | status::VOLTAGE_ENABLED,
            PowerState::FaultReactionActive => 0x0F,
            PowerState::Fault => 0x08,
        };
        bits | status::REMOTE
    }

    /// Whether the drive applies its torque setpoint.
    pub fn torque_enabled(self) -> bool {
        self == PowerState::OperationEnabled
    }

    /// The state after `command` (a drive's side of the machine; an internal fault is
    /// [`PowerState::FaultReactionActive`] → [`PowerState::Fault`], transitions 13–14).
    pub fn after(self, command: ControlCommand) -> PowerState {
        use ControlCommand as C;
        use PowerState as S;
        match (self, command) {
            (S::Fault, C::FaultReset) => S::SwitchOnDisabled,
            (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, _) => self,
            (S::OperationEnabled, C::QuickStop) => S::QuickStopActive,
            (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled,
            (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::QuickStopActive, _) => self,
            (_, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchOnDisabled, _) => self,
            (_, C::Shutdown) => S::ReadyToSwitchOn,
            (S::ReadyToSwitchOn, C::SwitchOn) => S::SwitchedOn,
            (S::ReadyToSwitchOn | S::SwitchedOn, C::EnableOperation) => S::OperationEnabled,
            (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn,
            (_, C::FaultReset) => self,
            (S::SwitchedOn, C::SwitchOn) | (S::OperationEnabled, C::EnableOperation) => self,
        }
    }

    /// The command that takes a drive in this state one step towards Operation enabled
    /// (`enable`) or towards Ready to switch on (not). A fault is left alone: only a fault
    /// reset (the gateway's reset) clears it.
    pub fn towards(self, enable: bool) -> ControlCommand {
        use ControlCommand as C;
        use PowerState as S;
        match (self, enable) {
            (S::SwitchOnDisabled, _) => C::Shutdown,
            (S::ReadyToSwitchOn, true) => C::SwitchOn,
            (S::SwitchedOn | S::OperationEnabled, true) => C::EnableOperation,
            (S::QuickStopActive, _) => C::DisableVoltage,
            (_, false) => C::Shutdown,
            (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, true) => C::DisableVoltage,
        }
    }
}

impl ControlCommand {
    /// The controlword.
    pub fn controlword(self) -> u16 {
        match self {
            ControlCommand::Shutdown => 0x0006,
            ControlCommand::SwitchOn => 0x0007,
            ControlCommand::EnableOperation => 0x000F,
            ControlCommand::DisableVoltage => 0x0000,
            ControlCommand::QuickStop => 0x0002,
            ControlCommand::FaultReset => 0x0080,
        }
    }

    /// The command a controlword gives, `previous` being the last one (bit 7's rising edge
    /// is a fault reset).
    pub fn from_controlword(cw: u16, previous: u16) -> ControlCommand {
        let bit = |n: u16| cw & 1 << n != 0;
        if bit(7) && previous & 0x80 == 0 {
            ControlCommand::FaultReset
        } else if !bit(1) {
            ControlCommand::DisableVoltage
        } else if !bit(2) {
            ControlCommand::QuickStop
        } else if !bit(0) {
            ControlCommand::Shutdown
        } else if !bit(3) {
            ControlCommand::SwitchOn
        } else {
            ControlCommand::EnableOperation
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ControlCommand as C;
    use PowerState as S;

    const ALL: [PowerState; 8] = [
        S::NotReadyToSwitchOn,
        S::SwitchOnDisabled,
        S::ReadyToSwitchOn,
        S::SwitchedOn,
        S::OperationEnabled,
        S::QuickStopActive,
        S::FaultReactionActive,
        S::Fault,
    ];

    #[test]
    fn statuswords_round_trip_and_match_the_standards_patterns() {
        for s in ALL {
            assert_eq!(S::from_statusword(s.statusword()), s, "{s:?}");
            // Warning and manufacturer bits do not change the state.
            assert_eq!(S::from_statusword(s.statusword() | status::WARNING | 0xC000), s);
        }
        assert_eq!(S::from_statusword(0x0250), S::SwitchOnDisabled);
        assert_eq!(S::from_statusword(0x0237), S::OperationEnabled);
        assert_eq!(S::from_statusword(0x0217), S::QuickStopActive);
        assert_eq!(S::from_statusword(0x0208), S::Fault);
    }

    #[test]
    fn controlwords_round_trip() {
        for c in [C::Shutdown, C::SwitchOn, C::EnableOperation, C::DisableVoltage, C::QuickStop] {
            assert_eq!(C::from_controlword(c.controlword(), 0), c);
        }
        assert_eq!(C::from_controlword(0x0080, 0x0000), C::FaultReset);
        // Bit 7 held high is no new reset: the rest of the word counts.
        assert_eq!(C::from_controlword(0x0080, 0x0080), C::DisableVoltage);
        assert_eq!(C::from_controlword(0x0086, 0x0080), C::Shutdown);
    }

    #[test]
    fn every_transition_of_the_standard() {
        let cases = [
            (2, S::SwitchOnDisabled, C::Shutdown, S::ReadyToSwitchOn),
            (3, S::ReadyToSwitchOn, C::SwitchOn, S::SwitchedOn),
            (4, S::SwitchedOn, C::EnableOperation, S::OperationEnabled),
            (5, S::OperationEnabled, C::SwitchOn, S::SwitchedOn),
            (6, S::SwitchedOn, C::Shutdown, S::ReadyToSwitchOn),
            (7, S::ReadyToSwitchOn, C::DisableVoltage, S::SwitchOnDisabled),
            (7, S::ReadyToSwitchOn, C::QuickStop, S::SwitchOnDisabled),
            (8, S::OperationEnabled, C::Shutdown, S::ReadyToSwitchOn),
            (9, S::OperationEnabled, C::DisableVoltage, S::SwitchOnDisabled),
            (10, S::SwitchedOn, C::DisableVoltage, S::SwitchOnDisabled),
            (10, S::SwitchedOn, C::QuickStop, S::SwitchOnDisabled),
            (11, S::OperationEnabled, C::QuickStop, S::QuickStopActive),
            (12, S::QuickStopActive, C::DisableVoltage, S::SwitchOnDisabled),
            (15, S::Fault, C::FaultReset, S::SwitchOnDisabled),
            (16, S::QuickStopActive, C::EnableOperation, S::OperationEnabled),
        ];
        for (n, from, command, to) in cases {
            assert_eq!(from.after(command), to, "transition {n}: {from:?} + {command:?}");
        }
        // A fault is left only by a fault reset; a quick stop only by disable voltage or
        // enable operation.
        for c in [C::Shutdown, C::SwitchOn, C::EnableOperation, C::DisableVoltage, C::QuickStop] {
            assert_eq!(S::Fault.after(c), S::Fault, "{c:?}");
        }
        for c in [C::Shutdown, C::SwitchOn, C::QuickStop, C::FaultReset] {
            assert_eq!(S::QuickStopActive.after(c), S::QuickStopActive, "{c:?}");
        }
        assert!(ALL.iter().filter(|s| s.torque_enabled()).eq([S::OperationEnabled].iter()));
    }

    #[test]
    fn the_master_walks_any_state_to_operation_enabled_and_back() {
        for start in [S::SwitchOnDisabled, S::ReadyToSwitchOn, S::SwitchedOn, S::QuickStopActive] {
            let mut s = start;
            for _ in 0..5 {
                s = s.after(s.towards(true));
            }
            assert_eq!(s, S::OperationEnabled, "from {start:?}");
            for _ in 0..3 {
                s = s.after(s.towards(false));
            }
            assert_eq!(s, S::ReadyToSwitchOn, "disabled from {start:?}");
        }
        // A fault stays until the reset; then the walk succeeds.
        let s = S::Fault;
        assert_eq!(s.after(s.towards(true)), S::Fault);
        let mut s = s.after(C::FaultReset);
        for _ in 0..3 {
            s = s.after(s.towards(true));
        }
        assert_eq!(s, S::OperationEnabled);
    }
}
