//! Dryden turbulence: a seeded, deterministic gust velocity added to the mean wind (the custom field,
//! or the constant wind), in the forms of MIL-F-8785C / MIL-HDBK-1797.
//!
//! The three components are independent Gaussian processes with Taylor's frozen-turbulence time
//! constant `T_i = L_i / V` (`L_i` the scale length, `V` the speed at which the turbulence is swept
//! past the vehicle):
//! - longitudinal `u`: `H_u(s) = sigma_u sqrt(2 T_u / pi) / (1 + T_u s)`; autocorrelation
//!   `sigma_u^2 exp(-|tau| / T_u)`;
//! - lateral `v` and vertical `w`: `H(s) = sigma sqrt(T / pi) (1 + sqrt(3) T s) / (1 + T s)^2`;
//!   autocorrelation `sigma^2 (1 - |tau| / (2 T)) exp(-|tau| / T)`.
//!
//! Each filter is realised as the chain `y1' = (-y1 + xi) / T`, `y2' = (-y2 + y1) / T` driven by
//! white noise of intensity `T`, whose stationary covariance is `[[1/2, 1/4], [1/4, 1/4]]`; then
//! `u = sigma_u sqrt(2) y1` and `v = sigma_v (sqrt(3) y1 + (1 - sqrt(3)) y2)` have exactly the
//! variances and autocorrelations above. The chain is discretised *exactly* for the step `h`
//! (transition `exp(A h)` and the integrated noise covariance, drawn through its Cholesky factor),
//! and it starts from its stationary distribution, so the statistics hold from the first step and do
//! not depend on the step size.
//!
//! Axes: `u` along the horizontal direction `azimuth_deg` (counter-clockwise from east), `v` the
//! horizontal direction 90 degrees to its left, `w` up. The velocity enters the rotor drag (and the
//! optional body drag) like the mean wind does; with RotorS's physics (no body drag), the vertical
//! component has no effect, because rotor drag acts only across the rotor axis.
//!
//! Random numbers: ChaCha8 seeded from the episode seed (a stream of its own, so switching the
//! turbulence on does not change the random gust schedule), normal deviates by Box-Muller: the same
//! sequence on every platform.

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::airframe::{finite, non_negative, positive};
use crate::error::ConfigError;

/// Dryden turbulence settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DrydenConfig {
    /// Standard deviations `[sigma_u, sigma_v, sigma_w]` (longitudinal, lateral, vertical), m/s.
    pub sigma_m_s: [f64; 3],
    /// Scale lengths `[L_u, L_v, L_w]`, m.
    pub length_m: [f64; 3],
    /// Speed at which the frozen turbulence is swept past the vehicle, m/s (for a hovering vehicle:
    /// the mean wind speed). Sets the time constants `T_i = L_i / V`.
    pub airspeed_m_s: f64,
    /// Direction of the longitudinal axis, degrees counter-clockwise from east (ENU +x).
    pub azimuth_deg: f64,
}

impl Default for DrydenConfig {
    /// MIL-F-8785C low-altitude turbulence at 10 m for a wind of 7.7 m/s (15 kt, "moderate") at 6 m
    /// (20 ft), swept past at 5 m/s ([`DrydenConfig::low_altitude`]`(7.7, 10.0, 5.0)`, rounded to the
    /// digits written here so that a TOML file can state it exactly).
    fn default() -> Self {
        Self {
            sigma_m_s: [1.45, 1.45, 0.77],
            length_m: [67.4, 67.4, 10.0],
            airspeed_m_s: 5.0,
            azimuth_deg: 0.0,
        }
    }
}

/// Metres per foot.
const FT: f64 = 0.3048;

impl DrydenConfig {
    /// MIL-F-8785C's low-altitude model (below 1000 ft): with `h` the altitude in feet and `W20` the
    /// wind speed at 20 ft, `sigma_w = 0.1 W20`, `sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4`,
    /// `L_w = h`, `L_u = L_v = h / (0.177 + 0.000823 h)^1.2` (feet). Inputs and outputs in SI:
    /// `w20_m_s` in m/s, `altitude_m` in m (at least 3 m is sensible), `airspeed_m_s` in m/s.
    pub fn low_altitude(w20_m_s: f64, altitude_m: f64, airspeed_m_s: f64) -> Self {
        let h_ft = altitude_m / FT;
        let k = 0.177 + 0.000823 * h_ft;
        let sigma_w = 0.1 * w20_m_s;
        let sigma_uv = sigma_w / k.powf(0.4);
        let l_uv = h_ft / k.powf(1.2) * FT;
        Self {
            sigma_m_s: [sigma_uv, sigma_uv, sigma_w],
            length_m: [l_uv, l_uv, altitude_m],
            airspeed_m_s,
            azimuth_deg: 0.0,
        }
    }

    /// Checks every field; the error names the first offending one (`prefix` is the TOML path).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        for i in 0..3 {
            non_negative(&format!("{prefix}.sigma_m_s[{i}]"), self.sigma_m_s[i])?;
            positive(&format!("{prefix}.length_m[{i}]"), self.length_m[i])?;
        }
        positive(&format!("{prefix}.airspeed_m_s"), self.airspeed_m_s)?;
        finite(&format!("{prefix}.azimuth_deg"), self.azimuth_deg)?;
        Ok(())
    }

    /// Time constants `T_i = L_i / V`, s.
    pub fn time_constants_s(&self) -> [f64; 3] {
        self.length_m.map(|l| l / self.airspeed_m_s)
    }
}

/// `J_m(r) = int_0^r x^m exp(-2 x) dx` for m = 0, 1, 2, accurate for small and large `r`.
fn moments(r: f64) -> [f64; 3] {
    if r < 0.5 {
        // Series: exp(-2x) = sum_k (-2)^k x^k / k!, so J_m = sum_k (-2)^k r^(k+m+1) / (k! (k+m+1)).
        let mut out = [0.0; 3];
        for (m, o) in out.iter_mut().enumerate() {
            let mut coef = 1.0; // (-2)^k / k!
            let mut rp = r.powi(m as i32 + 1); // r^(k+m+1)
            for k in 0..40 {
                let term = coef * rp / (k + m + 1) as f64;
                *o += term;
                if term.abs() < 1e-18 * o.abs() {
                    break;
                }
                coef *= -2.0 / (k + 1) as f64;
                rp *= r;
            }
        }
        out
    } else {
        let e = (-2.0 * r).exp();
        [
            0.5 * (1.0 - e),
            0.25 * (1.0 - e * (2.0 * r + 1.0)),
            0.25 * (1.0 - e * (2.0 * r * r + 2.0 * r + 1.0)),
        ]
    }
}

/// The exact one-step discretisation of the normalised chain for `r = h / T`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chain {
    /// `exp(-r)`.
    a: f64,
    /// `r exp(-r)`: the `y1 -> y2` entry of the transition.
    b: f64,
    /// Cholesky factor of the step's noise covariance `[[l11, 0], [l21, l22]]`.
    l11: f64,
    l21: f64,
    l22: f64,
}

impl Chain {
    fn new(r: f64) -> Self {
        let a = (-r).exp();
        let [j0, j1, j2] = moments(r);
        let l11 = j0.sqrt();
        let l21 = if l11 > 0.0 { j1 / l11 } else { 0.0 };
        let l22 = (j2 - l21 * l21).max(0.0).sqrt();
        Self {
            a,
            b: r * a,
            l11,
            l21,
            l22,
        }
    }

    fn step(&self, y: [f64; 2], n: [f64; 2]) -> [f64; 2] {
        [
            self.a * y[0] + self.l11 * n[0],
            self.b * y[0] + self.a * y[1] + self.l21 * n[0] + self.l22 * n[1],
        ]
    }
}

/// A draw from the chain's stationary distribution `[[1/2, 1/4], [1/4, 1/4]]`.
fn stationary(n: [f64; 2]) -> [f64; 2] {
    let l11 = 0.5f64.sqrt();
    let l21 = 0.25 / l11;
    let l22 = (0.25 - l21 * l21).sqrt();
    [l11 * n[0], l21 * n[0] + l22 * n[1]]
}

/// The turbulence generator of one episode: the three chains' states, their discretisation for the
/// physics step and the RNG. Part of the simulation state, so that a reset with the same seed replays
/// it exactly.
#[derive(Debug, Clone)]
pub struct DrydenState {
    rng: ChaCha8Rng,
    sigma: [f64; 3],
    chains: [Chain; 3],
    y: [[f64; 2]; 3],
    /// Longitudinal and lateral unit vectors, ENU (horizontal).
    axes: [Vector3<f64>; 2],
}

/// A standard normal deviate (Box-Muller, one of the pair), from 53-bit uniforms.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let unit = |rng: &mut ChaCha8Rng| (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let u1 = 1.0 - unit(rng); // (0, 1]
    let u2 = unit(rng);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Mixes the episode seed into the turbulence's own stream.
const STREAM: u64 = 0x9e37_79b9_7f4a_7c15;

impl DrydenState {
    /// A generator for an episode seeded with `seed`, advanced in steps of `dt_s`, started from the
    /// stationary distribution. `cfg` must have passed [`DrydenConfig::validate`].
    pub fn new(cfg: &DrydenConfig, seed: u64, dt_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ STREAM);
        let t = cfg.time_constants_s();
        let chains = t.map(|t| Chain::new(dt_s / t));
        let mut y = [[0.0; 2]; 3];
        for yi in &mut y {
            *yi = stationary([normal(&mut rng), normal(&mut rng)]);
        }
        let (s, c) = cfg.azimuth_deg.to_radians().sin_cos();
        Self {
            rng,
            sigma: cfg.sigma_m_s,
            chains,
            y,
            axes: [Vector3::new(c, s, 0.0), Vector3::new(-s, c, 0.0)],
        }
    }

    /// The components `[u, v, w]` now (longitudinal, lateral, vertical), m/s.
    pub fn components(&self) -> [f64; 3] {
        let r3 = 3f64.sqrt();
        let lateral = |y: [f64; 2]| r3 * y[0] + (1.0 - r3) * y[1];
        [
            self.sigma[0] * std::f64::consts::SQRT_2 * self.y[0][0],
            self.sigma[1] * lateral(self.y[1]),
            self.sigma[2] * lateral(self.y[2]),
        ]
    }

    /// The turbulence velocity now, world ENU, m/s.
    pub fn velocity_enu(&self) -> Vector3<f64> {
        let [u, v, w] = self.components();
        self.axes[0] * u + self.axes[1] * v + Vector3::new(0.0, 0.0, w)
    }

    /// Advances one step of the `dt_s` given to [`DrydenState::new`].
    pub fn advance(&mut self) {
        for i in 0..3 {
            let n = [normal(&mut self.rng), normal(&mut self.rng)];
            self.y[i] = self.chains[i].step(self.y[i], n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moments_by_quadrature(r: f64) -> [f64; 3] {
        let n = 200_000;
        let h = r / n as f64;
        let mut out = [0.0; 3];
        for k in 0..n {
            let x = (k as f64 + 0.5) * h;
            let e = (-2.0 * x).exp();
            out[0] += e * h;
            out[1] += x * e * h;
            out[2] += x * x * e * h;
        }
        out
    }

    #[test]
    fn the_noise_moments_match_quadrature_on_both_branches() {
        for r in [1e-4, 0.01, 0.3, 0.49, 0.51, 2.0, 10.0] {
            let a = moments(r);
            let b = moments_by_quadrature(r);
            for m in 0..3 {
                assert!(
                    (a[m] - b[m]).abs() <= 1e-6 * b[m].abs().max(1e-300) + 1e-15,
                    "r {r} m {m}: {} vs {}",
                    a[m],
                    b[m]
                );
            }
        }
    }

    /// Sample variance and autocorrelation at `lag` steps of one component.
    fn stats(x: &[f64], lag: usize) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let cov = x
            .windows(lag + 1)
            .map(|w| (w[0] - mean) * (w[lag] - mean))
            .sum::<f64>()
            / (x.len() - lag) as f64;
        (var, cov / var)
    }

    #[test]
    fn a_long_sample_has_the_models_variance_and_correlation() {
        // T = 0.5 s for u, 1 s for v, 0.25 s for w; 2,000,000 steps of 0.01 s = 20,000 s, i.e.
        // 40,000 / 20,000 / 80,000 correlation times.
        let cfg = DrydenConfig {
            sigma_m_s: [2.0, 1.5, 0.5],
            length_m: [2.5, 5.0, 1.25],
            airspeed_m_s: 5.0,
            azimuth_deg: 0.0,
        };
        cfg.validate("dryden").unwrap();
        let dt = 0.01;
        let mut st = DrydenState::new(&cfg, 42, dt);
        let n = 2_000_000;
        let mut xs: [Vec<f64>; 3] = [vec![], vec![], vec![]];
        for _ in 0..n {
            let c = st.components();
            for i in 0..3 {
                xs[i].push(c[i]);
            }
            st.advance();
        }
        let t = cfg.time_constants_s();
        for i in 0..3 {
            let lag = (t[i] / dt).round() as usize;
            let (var, rho) = stats(&xs[i], lag);
            let want_var = cfg.sigma_m_s[i].powi(2);
            assert!(
                (var / want_var - 1.0).abs() < 0.04,
                "component {i}: variance {var} vs {want_var}"
            );
            // At a lag of one time constant: exp(-1) (longitudinal), exp(-1) / 2 (lateral, vertical).
            let want_rho = if i == 0 {
                (-1f64).exp()
            } else {
                0.5 * (-1f64).exp()
            };
            assert!(
                (rho - want_rho).abs() < 0.02,
                "component {i}: correlation at T {rho} vs {want_rho}"
            );
            // At 3 T the lateral forms have crossed zero (at 2 T): (1 - 3/2) e^-3 < 0.
            let (_, rho3) = stats(&xs[i], 3 * lag);
            let want3 = if i == 0 {
                (-3f64).exp()
            } else {
                -0.5 * (-3f64).exp()
            };
            assert!(
                (rho3 - want3).abs() < 0.02,
                "component {i}: {rho3} vs {want3}"
            );
        }
    }

    #[test]
    fn the_same_seed_replays_and_another_differs() {
        let cfg = DrydenConfig::default();
        let run = |seed| {
            let mut st = DrydenState::new(&cfg, seed, 0.005);
            (0..1000)
                .map(|_| {
                    st.advance();
                    st.velocity_enu()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn the_axes_follow_the_azimuth() {
        let cfg = DrydenConfig {
            sigma_m_s: [1.0, 0.0, 0.0],
            azimuth_deg: 90.0,
            ..Default::default()
        };
        let st = DrydenState::new(&cfg, 1, 0.01);
        let v = st.velocity_enu();
        assert!(v.x.abs() < 1e-12 && v.y != 0.0 && v.z == 0.0, "{v:?}");
    }

    #[test]
    fn low_altitude_follows_mil_f_8785c() {
        // h = 1000 ft would be the model's top; at 50 ft: k = 0.177 + 0.04115.
        let c = DrydenConfig::low_altitude(10.0, 50.0 * FT, 5.0);
        let k: f64 = 0.177 + 0.000823 * 50.0;
        assert!((c.sigma_m_s[2] - 1.0).abs() < 1e-12);
        assert!((c.sigma_m_s[0] - 1.0 / k.powf(0.4)).abs() < 1e-12);
        assert!((c.length_m[2] - 50.0 * FT).abs() < 1e-9);
        assert!((c.length_m[0] - 50.0 / k.powf(1.2) * FT).abs() < 1e-9);
        // The default is the moderate low-altitude case, rounded.
        let (d, m) = (
            DrydenConfig::default(),
            DrydenConfig::low_altitude(7.7, 10.0, 5.0),
        );
        for i in 0..3 {
            assert!(
                (d.sigma_m_s[i] - m.sigma_m_s[i]).abs() < 0.01,
                "{d:?} {m:?}"
            );
            assert!((d.length_m[i] - m.length_m[i]).abs() < 0.05, "{d:?} {m:?}");
        }
        let bad = DrydenConfig {
            length_m: [1.0, 0.0, 1.0],
            ..Default::default()
        };
        let e = bad.validate("wind.dryden").unwrap_err().to_string();
        assert!(e.contains("wind.dryden.length_m[1]"), "{e}");
    }
}
