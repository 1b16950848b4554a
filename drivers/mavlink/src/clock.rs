//! The vehicle's clock on ours. A state message says when the vehicle measured it (ODOMETRY
//! `time_usec`, LOCAL_POSITION_NED `time_boot_ms`), and the dt over which the adaptive laws
//! (eqs. 15–19, 31) integrate must be the vehicle's, not the gaps between our receive times,
//! which stretch and shrink with the network and the scheduler.
//!
//! [`VehicleClock`] maps a vehicle time onto ours with the least-delay offset: the transport
//! delay is never negative, so the smallest (receive − vehicle) gap seen is the closest to
//! the clocks' true offset. It is relaxed by at most [`DRIFT`] of the vehicle time that
//! passed, to follow clocks that run at slightly different rates, and restarted when the
//! vehicle's time goes back (a reboot). A stamp is never later than its receive time.

/// The clock-rate difference followed, 100 ppm: crystals are within ±50 ppm.
pub const DRIFT: f64 = 1e-4;

/// Maps vehicle times (µs) onto our receive-time axis (µs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleClock {
    /// (the least receive − vehicle offset, the vehicle time it was last updated at), µs.
    offset: Option<(i64, u64)>,
}

impl VehicleClock {
    /// Our time (µs, on the receive axis) of a message the vehicle stamped `vehicle_us` and
    /// we received at `received_us`. A vehicle time of 0 means "unknown": the receive time.
    pub fn stamp(&mut self, vehicle_us: u64, received_us: u64) -> u64 {
        if vehicle_us == 0 {
            return received_us;
        }
        let gap = received_us as i64 - vehicle_us as i64;
        let offset = match self.offset {
            Some((least, at)) if vehicle_us >= at => {
                let relaxed = least + ((vehicle_us - at) as f64 * DRIFT) as i64;
                relaxed.min(gap)
            }
            _ => gap, // the first message, or the vehicle restarted its clock
        };
        self.offset = Some((offset, vehicle_us));
        (vehicle_us as i64 + offset).clamp(0, received_us as i64) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jittery_delays_keep_the_vehicles_spacing() {
        let mut clock = VehicleClock::default();
        // The vehicle stamps every 10 ms; the delay is 2 ms plus up to 5 ms of jitter, with
        // the least delay seen first.
        let stamps: Vec<u64> = (0..100u64)
            .map(|i| {
                let sent = 1_000_000 + i * 10_000;
                let jitter = (i * 7_919) % 5_000;
                clock.stamp(sent, 5_000_000 + sent + 2_000 + jitter)
            })
            .collect();
        for (i, w) in stamps.windows(2).enumerate() {
            // The relaxation may add 1 µs per 10 ms; the jitter of up to 5 ms is gone.
            assert!((w[1] - w[0]).abs_diff(10_000) <= 1, "step {i}: {}", w[1] - w[0]);
        }
        assert_eq!(stamps[0], 6_002_000, "the least-delay receive time");
    }

    #[test]
    fn a_stamp_is_never_after_its_receive_time() {
        let mut clock = VehicleClock::default();
        assert_eq!(clock.stamp(1_000, 50_000), 50_000);
        // A faster message than the first: the offset shrinks to it.
        assert_eq!(clock.stamp(2_000, 50_500), 50_500);
        assert_eq!(clock.stamp(3_000, 60_000), 51_500);
    }

    #[test]
    fn a_vehicle_reboot_restarts_the_mapping() {
        let mut clock = VehicleClock::default();
        clock.stamp(900_000_000, 1_000_000);
        assert_eq!(clock.stamp(1_000, 2_000_000), 2_000_000, "time went back: a new offset");
        // 10 ms of vehicle time later, 3 ms late: 10 ms on (+1 µs of relaxation).
        assert_eq!(clock.stamp(11_000, 2_013_000), 2_010_001);
    }

    #[test]
    fn a_slower_vehicle_clock_is_followed() {
        let mut clock = VehicleClock::default();
        // The vehicle's clock runs 50 ppm slow (its 1 s is our 1.00005 s), under a steady
        // 1 ms delay: the offset grows 50 µs a second, within the relaxation, so every
        // stamp stays at its receive time instead of falling behind by 50 µs a second.
        for i in 0..=3_600u64 {
            let vehicle = 1 + i * 1_000_000;
            let received = vehicle + i * 50 + 1_000;
            assert_eq!(clock.stamp(vehicle, received), received, "second {i}");
        }
    }

    #[test]
    fn unknown_vehicle_time_is_the_receive_time() {
        let mut clock = VehicleClock::default();
        assert_eq!(clock.stamp(0, 1_234), 1_234);
        assert_eq!(clock.offset, None);
    }
}
