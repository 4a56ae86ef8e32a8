//! SAC (original, with V, and CER) learns a small task within a bounded number of steps: drive a 1-D
//! double integrator to the origin and stop there. A random policy almost never manages it.
#![cfg(feature = "train")]

use gustpilot::agent::{Replay, Sac, SacConfig, Standardizer};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use tch::Tensor;

const DT: f32 = 0.1;
const MAX_STEPS: usize = 60;

/// x'' = a, a in [-1, 1]; success: |x| < 0.1 and |v| < 0.2; failure: |x| > 3.
fn step(s: [f32; 2], a: f32) -> ([f32; 2], f32, bool, bool) {
    let v = s[1] + a.clamp(-1.0, 1.0) * DT;
    let x = s[0] + v * DT;
    let success = x.abs() < 0.1 && v.abs() < 0.2;
    let failure = x.abs() > 3.0;
    let r = if success {
        10.0
    } else if failure {
        -10.0
    } else {
        -0.1 * x.abs() - 0.01
    };
    ([x, v], r, success, failure)
}

struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / ((1u64 << 24) as f32)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() * n as f32) as usize % n
    }
}

fn start(rng: &mut Lcg) -> [f32; 2] {
    let x = 0.5 + rng.next() * 1.5;
    [if rng.next() < 0.5 { -x } else { x }, 0.0]
}

fn success_rate(mut act: impl FnMut([f32; 2]) -> f32, rng: &mut Lcg, n: usize) -> f64 {
    let mut ok = 0;
    for _ in 0..n {
        let mut s = start(rng);
        for _ in 0..MAX_STEPS {
            let (s2, _, success, failure) = step(s, act(s));
            s = s2;
            if success {
                ok += 1;
            }
            if success || failure {
                break;
            }
        }
    }
    ok as f64 / n as f64
}

#[test]
fn sac_learns_a_double_integrator_that_a_random_policy_cannot() {
    tch::manual_seed(0);
    tch::set_num_threads(1);
    let mut rng = Lcg(7);
    let mut noise = Lcg(3);
    let mut torch_rng = ChaCha8Rng::seed_from_u64(11);
    let random = success_rate(|_| noise.next() * 2.0 - 1.0, &mut Lcg(99), 100);
    let cfg = SacConfig {
        hidden: vec![64, 64],
        batch: 64,
        replay_capacity: 20_000,
        initial_random_steps: 500,
        alpha: 0.05,
        ..Default::default()
    };
    let mut sac = Sac::new(2, &[-1.0], &[1.0], cfg.clone()).unwrap();
    let mut rb = Replay::new(cfg.replay_capacity, 2, 1);
    let mut s = start(&mut rng);
    let mut t = 0;
    // 10,000 steps: every seed of torch and of the policy noise tried (0-5) passes; at 6,000, about
    // half fell short of 0.8, whichever form of the update (the run is chaotic in the rounding).
    let total = 10000u64;
    for k in 0..total {
        let a = if k < cfg.initial_random_steps {
            rng.next() * 2.0 - 1.0
        } else {
            let st = Tensor::from_slice(&s).view([1, 2]);
            let (a, _, _, _) = tch::no_grad(|| sac.actor.sample(&st));
            a.double_value(&[0, 0]) as f32
        };
        let (s2, r, success, failure) = step(s, a);
        t += 1;
        // Termination (success, failure) is stored; truncation (the step limit) bootstraps.
        rb.push(&s, &[a], r, &s2, success || failure);
        s = s2;
        if success || failure || t >= MAX_STEPS {
            s = start(&mut rng);
            t = 0;
        }
        if k >= cfg.initial_random_steps {
            let idx = rb.sample_indices(cfg.batch, cfg.cer, |n| rng.below(n));
            sac.update(&rb.batch(&idx, &Standardizer::identity(2)), &mut torch_rng);
        }
    }
    let learned = success_rate(
        |s| {
            let st = Tensor::from_slice(&s).view([1, 2]);
            tch::no_grad(|| sac.actor.deterministic(&st)).double_value(&[0, 0]) as f32
        },
        &mut Lcg(99),
        100,
    );
    assert!(random < 0.2, "random policy {random}");
    assert!(
        learned >= 0.8,
        "SAC after {total} steps: {learned} (random: {random})"
    );
}
