//! What a control tick's setpoint frames need from the drives' protocol state, and the
//! lock-free slot it crosses threads in. The receive task (and the control thread's own arm,
//! disarm, reset and stop) work out the [`Plan`] under the drives' lock after every change
//! and store it; the control thread loads it each tick and its [`crate::SetpointEncoder`]
//! makes the frames, so the tick takes no lock and never waits for the receive task.

use std::sync::atomic::{AtomicU64, Ordering};

/// The protocol state one tick's setpoint frames depend on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Plan {
    /// Torque may go out (armed, both drives confirmed enabled).
    pub driving: bool,
    /// Each drive's controlword (CiA 402; unused by ODrive).
    pub controlwords: [u16; 2],
    /// Fault resets asked for so far (wrapping): each change is one fault-reset controlword.
    pub resets: u8,
    /// Each drive's rated torque 0x6076, mN·m, the per-mille scale (CiA 402; 0 until read).
    pub rated_torque_mnm: [u32; 2],
}

/// A [`Plan`] shared between threads without a lock: two words, the rated torques (which
/// change only during a drive's bring-up, while torque cannot go out) stored first.
#[derive(Debug, Default)]
pub struct PlanSlot {
    state: AtomicU64,
    scale: AtomicU64,
}

impl PlanSlot {
    /// Publishes `plan`.
    pub fn store(&self, plan: Plan) {
        let [r, l] = plan.rated_torque_mnm.map(u64::from);
        self.scale.store(r | l << 32, Ordering::Release);
        let [c0, c1] = plan.controlwords.map(u64::from);
        let state = u64::from(plan.driving) | c0 << 1 | c1 << 17 | u64::from(plan.resets) << 33;
        self.state.store(state, Ordering::Release);
    }

    /// The newest plan.
    pub fn load(&self) -> Plan {
        let state = self.state.load(Ordering::Acquire);
        let scale = self.scale.load(Ordering::Acquire);
        Plan {
            driving: state & 1 == 1,
            controlwords: [(state >> 1) as u16, (state >> 17) as u16],
            resets: (state >> 33) as u8,
            rated_torque_mnm: [scale as u32, (scale >> 32) as u32],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_comes_back_as_stored() {
        let slot = PlanSlot::default();
        assert_eq!(slot.load(), Plan::default());
        let plan = Plan {
            driving: true,
            controlwords: [0x000F, 0xFFFF],
            resets: 255,
            rated_torque_mnm: [20_000, u32::MAX],
        };
        slot.store(plan);
        assert_eq!(slot.load(), plan);
        slot.store(Plan { driving: false, resets: 0, ..plan });
        assert_eq!(slot.load(), Plan { driving: false, resets: 0, ..plan });
    }
}
