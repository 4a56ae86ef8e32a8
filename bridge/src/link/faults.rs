//! Link faults on demand, for testing controllers as they would meet a real radio: seeded datagram
//! loss, added latency with jitter, duplication and reordering, on every link and in both
//! directions. Off by default.
//!
//! In real time they act on datagrams in wall time. In lockstep they act on the offboard setpoints
//! only, in agent steps (a setpoint delayed by d takes effect round(d / agent period) steps later, a
//! lost one never; the step itself still happens, so the client's end-of-step ODOMETRY always
//! comes): one seed and one setpoint sequence still give one trajectory.

/// Fault errors.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FaultError {
    /// A probability outside [0, 1].
    #[error("{what} must be a probability in [0, 1], got {value}")]
    Probability {
        /// Which setting.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A delay that does not parse or is out of range.
    #[error("link delay `{0}`: expected e.g. 50ms or 20ms..80ms (0 to 10 s, min <= max)")]
    Delay(String),
}

/// The fault settings (the same on every link; each link and direction has its own random stream).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkFaults {
    /// Probability that a datagram is lost.
    pub loss: f64,
    /// Added latency, uniform in [min, max], s.
    pub delay_s: (f64, f64),
    /// Probability that a datagram arrives twice.
    pub duplicate: f64,
    /// Probability that a datagram is held back so that later ones overtake it.
    pub reorder: f64,
    /// Seed of the random streams.
    pub seed: u64,
}

impl LinkFaults {
    /// Whether no fault is configured.
    pub fn is_off(&self) -> bool {
        self.loss == 0.0 && self.delay_s.1 == 0.0 && self.duplicate == 0.0 && self.reorder == 0.0
    }

    /// Checks the probabilities and the delay range.
    pub fn validate(&self) -> Result<(), FaultError> {
        for (what, value) in [
            ("link loss", self.loss),
            ("link duplication", self.duplicate),
            ("link reordering", self.reorder),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(FaultError::Probability { what, value });
            }
        }
        let (lo, hi) = self.delay_s;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 10.0) {
            return Err(FaultError::Delay(format!("{lo}..{hi} s")));
        }
        Ok(())
    }

    /// Parses a delay: `50ms`, `0.05s`, `20ms..80ms` (a bare number is milliseconds).
    pub fn parse_delay(s: &str) -> Result<(f64, f64), FaultError> {
        let one = |t: &str| -> Option<f64> {
            let t = t.trim();
            let (num, scale) = if let Some(n) = t.strip_suffix("ms") {
                (n, 1e-3)
            } else if let Some(n) = t.strip_suffix('s') {
                (n, 1.0)
            } else {
                (t, 1e-3)
            };
            num.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .map(|v| v * scale)
        };
        let bad = || FaultError::Delay(s.to_owned());
        let (lo, hi) = match s.split_once("..") {
            Some((a, b)) => (one(a).ok_or_else(bad)?, one(b).ok_or_else(bad)?),
            None => {
                let v = one(s).ok_or_else(bad)?;
                (v, v)
            }
        };
        if !(0.0 <= lo && lo <= hi && hi <= 10.0) {
            return Err(bad());
        }
        Ok((lo, hi))
    }
}

/// splitmix64: small, fast, and the same on every platform.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Which way a datagram travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Into the vehicle.
    In = 0,
    /// Out of the vehicle.
    Out = 1,
}

/// The random streams and the settings.
#[derive(Debug, Clone)]
pub struct FaultState {
    cfg: LinkFaults,
    rngs: [[Rng; 2]; 2],
    /// Datagrams (or lockstep setpoints) lost so far.
    pub lost: u64,
}

impl FaultState {
    /// The state for `cfg`: one stream per link and direction, all from `cfg.seed`.
    pub fn new(cfg: LinkFaults) -> Self {
        let r = |k: u64| Rng(cfg.seed ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03));
        Self {
            cfg,
            rngs: [[r(1), r(2)], [r(3), r(4)]],
            lost: 0,
        }
    }

    /// Whether any fault is configured.
    pub fn active(&self) -> bool {
        !self.cfg.is_off()
    }

    /// The delays (s) after which copies of one datagram on `link` arrive: none if it is lost, two
    /// if it is duplicated. A fixed number of draws per datagram, so the streams stay aligned.
    pub fn fate(&mut self, link: usize, dir: Direction) -> Vec<f64> {
        let c = self.cfg;
        let rng = &mut self.rngs[link.min(1)][dir as usize];
        let (u_loss, u_delay, u_dup, u_dup_delay, u_reorder) =
            (rng.unit(), rng.unit(), rng.unit(), rng.unit(), rng.unit());
        if u_loss < c.loss {
            self.lost += 1;
            return Vec::new();
        }
        let (lo, hi) = c.delay_s;
        let mut delay = lo + (hi - lo) * u_delay;
        if u_reorder < c.reorder {
            // Held back past the longest delay: whatever follows overtakes it.
            delay += hi.max(0.01);
        }
        let mut delays = vec![delay];
        if u_dup < c.duplicate {
            delays.push(lo + (hi - lo) * u_dup_delay);
        }
        delays
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_parse_with_units_and_ranges() {
        assert_eq!(LinkFaults::parse_delay("20ms..80ms"), Ok((0.02, 0.08)));
        assert_eq!(LinkFaults::parse_delay("50ms"), Ok((0.05, 0.05)));
        assert_eq!(LinkFaults::parse_delay("0.1s"), Ok((0.1, 0.1)));
        assert_eq!(LinkFaults::parse_delay("30"), Ok((0.03, 0.03)));
        for bad in ["80ms..20ms", "abc", "-5ms", "NaNms", "20s", ""] {
            assert!(LinkFaults::parse_delay(bad).is_err(), "{bad}");
        }
        let f = LinkFaults {
            loss: 1.5,
            ..Default::default()
        };
        assert!(f.validate().is_err());
        assert!(LinkFaults::default().is_off());
    }

    #[test]
    fn fates_follow_the_probabilities_and_the_seed() {
        let cfg = LinkFaults {
            loss: 0.1,
            delay_s: (0.02, 0.08),
            duplicate: 0.05,
            reorder: 0.0,
            seed: 42,
        };
        let mut a = FaultState::new(cfg);
        let mut b = FaultState::new(cfg);
        let n = 20_000;
        let (mut lost, mut dup) = (0, 0);
        for _ in 0..n {
            let fa = a.fate(1, Direction::In);
            assert_eq!(fa, b.fate(1, Direction::In), "one seed, one sequence");
            match fa.len() {
                0 => lost += 1,
                2 => dup += 1,
                _ => {}
            }
            assert!(fa.iter().all(|d| (0.02..=0.08).contains(d)), "{fa:?}");
        }
        let lost_frac = f64::from(lost) / f64::from(n);
        let dup_frac = f64::from(dup) / f64::from(n);
        assert!((lost_frac - 0.1).abs() < 0.01, "{lost_frac}");
        assert!((dup_frac - 0.045).abs() < 0.01, "{dup_frac}");
        // Another seed, another sequence.
        let mut c = FaultState::new(LinkFaults { seed: 43, ..cfg });
        let mut d = FaultState::new(cfg);
        let differ = (0..100).any(|_| c.fate(0, Direction::Out) != d.fate(0, Direction::Out));
        assert!(differ);
    }

    #[test]
    fn reordered_datagrams_are_held_back_past_the_longest_delay() {
        let mut s = FaultState::new(LinkFaults {
            reorder: 1.0,
            delay_s: (0.0, 0.05),
            ..Default::default()
        });
        let d = s.fate(0, Direction::Out);
        assert_eq!(d.len(), 1);
        assert!(d[0] >= 0.05);
    }
}
