//! Motor faults: a per-motor efficiency in the RotorS motor model, and a seeded fault schedule.
//!
//! Every motor has an efficiency `e` in [0, 1], the fraction of its nominal thrust that it still
//! delivers for a given command: 1 is nominal, 0 is a motor that gives no thrust. The motor model
//! stays RotorS's first-order lag, towards `sqrt(e)` times the commanded rotor speed, so at steady
//! state the thrust `k_T w^2` (and the yaw moment `c_M T`) is `e` times nominal and the rotor drag and
//! rolling moment follow the slower rotor; a motor that is off spins down with the down time constant
//! and then stands still. The RotorS low-level controller keeps allocating as RotorS does: it does not
//! know about the fault and does not reallocate. With every efficiency at 1 the arithmetic is the
//! nominal model's, bit for bit.
//!
//! [`FaultConfig`] (`[faults]` in a simulator TOML, `[sim.faults]` in a scenario) schedules one
//! motor's fault per episode: its time is drawn uniformly from the window `at_s` with the episode
//! seed (a random stream of its own, so the gusts and the turbulence of a seed are unchanged by it).
//! A reset restores every motor to nominal and draws the episode's fault time anew.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// One motor failing in every episode, at a time drawn from a window with the episode seed.
/// The default (no `motor`) is no fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// The motor that fails, counted from 1 in the airframe's rotor order (MAVLink's motor
    /// instance numbering); absent: no fault.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor: Option<usize>,
    /// The fraction of its nominal thrust the motor keeps after the fault, in [0, 1]; 0: off.
    pub efficiency: f64,
    /// `[lo, hi]`, s of sim time after a reset: the window the fault time is drawn from, uniformly,
    /// with the episode seed (`lo = hi`: at that time in every episode).
    pub at_s: [f64; 2],
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            motor: None,
            efficiency: 0.0,
            at_s: [0.0, 0.0],
        }
    }
}

/// Why a [`FaultConfig`] is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultConfigError {
    /// `motor` is not one of the airframe's rotors.
    #[error("faults.motor = {motor}: the airframe's motors are 1..={rotors}")]
    Motor {
        /// The motor asked for, counted from 1.
        motor: usize,
        /// Rotors on the airframe.
        rotors: usize,
    },
    /// `efficiency` is outside [0, 1] or not finite.
    #[error("faults.efficiency = {0}: must be a thrust fraction in [0, 1]")]
    Efficiency(f64),
    /// `at_s` is no window `0 <= lo <= hi` of finite times.
    #[error("faults.at_s = [{lo}, {hi}]: must be finite with 0 <= lo <= hi")]
    Window {
        /// Lower end, s.
        lo: f64,
        /// Upper end, s.
        hi: f64,
    },
}

/// A motor fault of one episode: which motor, from when, how much thrust it keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduledFault {
    /// Sim time after the reset at which the fault sets in, s.
    pub time_s: f64,
    /// The motor, counted from 0 (the rotor index).
    pub rotor: usize,
    /// The efficiency it has from then on.
    pub efficiency: f64,
}

/// Mixes the episode seed into the fault schedule's own stream.
const STREAM: u64 = 0x5851_f42d_4c95_7f2d;

impl FaultConfig {
    /// Whether this schedules no fault.
    pub fn is_none(&self) -> bool {
        self.motor.is_none()
    }

    /// Checks the fields against an airframe of `rotors` rotors.
    pub fn validate(&self, rotors: usize) -> Result<(), FaultConfigError> {
        if let Some(motor) = self.motor
            && !(1..=rotors).contains(&motor)
        {
            return Err(FaultConfigError::Motor { motor, rotors });
        }
        valid_efficiency(self.efficiency).map_err(FaultConfigError::Efficiency)?;
        let [lo, hi] = self.at_s;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
            return Err(FaultConfigError::Window { lo, hi });
        }
        Ok(())
    }

    /// The fault of the episode seeded with `seed`, if any: its time drawn uniformly from `at_s`.
    /// The config must have passed [`FaultConfig::validate`].
    pub fn schedule(&self, seed: u64) -> Option<ScheduledFault> {
        let motor = self.motor?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ STREAM);
        // 53 random bits in [0, 1): the same stream on every platform.
        let u = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        let [lo, hi] = self.at_s;
        Some(ScheduledFault {
            time_s: lo + (hi - lo) * u,
            rotor: motor - 1,
            efficiency: self.efficiency,
        })
    }
}

/// `e` if it is a thrust fraction in [0, 1], else `Err(e)`.
pub(crate) fn valid_efficiency(e: f64) -> Result<f64, f64> {
    if (0.0..=1.0).contains(&e) {
        Ok(e)
    } else {
        Err(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_no_fault_and_valid() {
        let f = FaultConfig::default();
        assert!(f.is_none());
        assert_eq!(f.validate(6), Ok(()));
        assert_eq!(f.schedule(7), None);
    }

    #[test]
    fn bad_fields_are_refused_by_name() {
        let with = |motor, efficiency, at_s| FaultConfig {
            motor,
            efficiency,
            at_s,
        };
        assert_eq!(
            with(Some(0), 0.0, [0.0, 0.0]).validate(6),
            Err(FaultConfigError::Motor {
                motor: 0,
                rotors: 6
            })
        );
        assert!(matches!(
            with(Some(7), 0.0, [0.0, 0.0]).validate(6),
            Err(FaultConfigError::Motor { motor: 7, .. })
        ));
        for e in [-0.1, 1.5, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                with(Some(3), e, [0.0, 0.0]).validate(6),
                Err(FaultConfigError::Efficiency(_))
            ));
        }
        for w in [
            [2.0, 1.0],
            [-1.0, 1.0],
            [0.0, f64::NAN],
            [0.0, f64::INFINITY],
        ] {
            assert!(matches!(
                with(Some(3), 0.5, w).validate(6),
                Err(FaultConfigError::Window { .. })
            ));
        }
        assert_eq!(with(Some(6), 1.0, [1.0, 1.0]).validate(6), Ok(()));
    }

    #[test]
    fn the_fault_time_is_drawn_in_the_window_and_replays_with_the_seed() {
        let f = FaultConfig {
            motor: Some(3),
            efficiency: 0.5,
            at_s: [2.0, 8.0],
        };
        let times: Vec<f64> = (0..200).map(|s| f.schedule(s).unwrap().time_s).collect();
        assert!(times.iter().all(|t| (2.0..8.0).contains(t)));
        assert!(times.iter().any(|&t| t < 3.0) && times.iter().any(|&t| t > 7.0));
        for s in 0..200 {
            let a = f.schedule(s).unwrap();
            assert_eq!(a.time_s.to_bits(), times[s as usize].to_bits());
            assert_eq!((a.rotor, a.efficiency), (2, 0.5));
        }
        let fixed = FaultConfig {
            at_s: [4.0, 4.0],
            ..f
        };
        assert_eq!(fixed.schedule(11).unwrap().time_s, 4.0);
    }
}
