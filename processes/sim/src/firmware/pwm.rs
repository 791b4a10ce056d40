//! The PWM the servo nodes drive their H-bridges with (SPEC §1, thesis §6.4).
//!
//! One PWM cycle has 1024 slots; the duty is how many of them are "on". The bridge is driven in
//! locked anti-phase: during the on slots the motor sees +12 V, during the rest −12 V, so the
//! average voltage is `12·(2·duty/1024 − 1)`: 1024 slots is +12 V, 0 is −12 V and 512 is 0 V.
//! The laws work in the signed effort `duty − 512`, ±512 counts, which is what the thesis plots
//! as the control signal ("signed PWM duty cycle ratio value, changing in range [−512, 512] of
//! bits corresponding to motor voltage in range [−12, 12] of Volts").

/// Slots per PWM cycle; also the duty of full +12 V.
pub const PWM_SLOTS: u16 = 1024;

/// The duty of zero effort (0 V): half the slots.
pub const PWM_ZERO_SLOTS: u16 = PWM_SLOTS / 2;

/// The largest signed effort, PWM counts: full supply either way.
pub const EFFORT_MAX_COUNTS: i16 = PWM_ZERO_SLOTS as i16;

/// The supply the H-bridge switches, V: ±[`EFFORT_MAX_COUNTS`] is ± this.
pub const SUPPLY_VOLTS: f64 = 12.0;

/// The duty, 0..=1024 slots, of a signed effort; efforts beyond ±512 are clamped (the bridge
/// cannot do more than full supply).
pub fn duty_slots_from_effort(effort_counts: i16) -> u16 {
    let e = effort_counts.clamp(-EFFORT_MAX_COUNTS, EFFORT_MAX_COUNTS);
    // 512 + e is in 0..=1024 after the clamp.
    (i32::from(PWM_ZERO_SLOTS) + i32::from(e)) as u16
}

/// The signed effort, ±512 PWM counts, of a duty; duties beyond 1024 slots are clamped.
pub fn effort_from_duty_slots(duty_slots: u16) -> i16 {
    let d = duty_slots.min(PWM_SLOTS);
    (i32::from(d) - i32::from(PWM_ZERO_SLOTS)) as i16
}

/// The average motor voltage, V, of a signed effort (clamped to ±512): `12·effort/512`.
pub fn volts_from_effort(effort_counts: i16) -> f64 {
    let e = effort_counts.clamp(-EFFORT_MAX_COUNTS, EFFORT_MAX_COUNTS);
    SUPPLY_VOLTS * f64::from(e) / f64::from(EFFORT_MAX_COUNTS)
}

/// The average motor voltage, V, of a duty (clamped to 1024 slots): `12·(2·duty/1024 − 1)`.
pub fn volts_from_duty_slots(duty_slots: u16) -> f64 {
    volts_from_effort(effort_from_duty_slots(duty_slots))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_thesis_end_points() {
        assert_eq!(duty_slots_from_effort(0), 512);
        assert_eq!(duty_slots_from_effort(512), 1024);
        assert_eq!(duty_slots_from_effort(-512), 0);
        assert_eq!(duty_slots_from_effort(100), 612);
        assert_eq!(duty_slots_from_effort(-100), 412);
        assert_eq!(effort_from_duty_slots(1024), 512);
        assert_eq!(effort_from_duty_slots(0), -512);
        assert_eq!(effort_from_duty_slots(512), 0);
        assert_eq!(volts_from_duty_slots(1024), 12.0);
        assert_eq!(volts_from_duty_slots(0), -12.0);
        assert_eq!(volts_from_duty_slots(512), 0.0);
        assert_eq!(volts_from_effort(256), 6.0);
        assert_eq!(volts_from_effort(-128), -3.0);
    }

    #[test]
    fn out_of_range_values_are_clamped() {
        assert_eq!(duty_slots_from_effort(600), 1024);
        assert_eq!(duty_slots_from_effort(i16::MIN), 0);
        assert_eq!(duty_slots_from_effort(i16::MAX), 1024);
        assert_eq!(effort_from_duty_slots(u16::MAX), 512);
        assert_eq!(volts_from_effort(1000), 12.0);
        assert_eq!(volts_from_effort(-1000), -12.0);
    }

    proptest! {
        #[test]
        fn effort_and_duty_round_trip(effort in -512i16..=512, duty in 0u16..=1024) {
            prop_assert_eq!(effort_from_duty_slots(duty_slots_from_effort(effort)), effort);
            prop_assert_eq!(duty_slots_from_effort(effort_from_duty_slots(duty)), duty);
            let v = volts_from_effort(effort);
            prop_assert!((v - 12.0 * f64::from(effort) / 512.0).abs() < 1e-12);
            prop_assert!((-12.0..=12.0).contains(&v));
            // Monotone: one more slot is 12/512 V more.
            if duty < 1024 {
                let step = volts_from_duty_slots(duty + 1) - volts_from_duty_slots(duty);
                prop_assert!((step - 12.0 / 512.0).abs() < 1e-12);
            }
        }
    }
}
