//! A regression test of the SAC code on a standard benchmark: Gymnasium's Pendulum-v1
//! (`gustpilot::agent::pendulum`). Stable-Baselines3's SAC reaches a mean return of about -150 to -200 by
//! 20,000 steps; here the paper's SAC (original variant, V network, fixed alpha, CER) with smaller
//! networks must reach -200 or better within 15,000 steps, where the untrained policy scores below
//! -1,000. Seeded; torch on one thread.
#![cfg(feature = "train")]

use gustpilot::agent::pendulum::{MAX_TORQUE, Pendulum};
use gustpilot::agent::{Replay, Sac, SacConfig, Standardizer};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use tch::Tensor;

fn f32s(o: &[f64; 3]) -> [f32; 3] {
    o.map(|v| v as f32)
}

/// Mean return of the deterministic policy over `n` seeded episodes.
fn evaluate(sac: &Sac, n: u64) -> f64 {
    let mut total = 0.0;
    for seed in 0..n {
        let mut env = Pendulum::new(1_000 + seed);
        total += env.episode_return(|o| {
            let s = Tensor::from_slice(&f32s(o)).view([1, 3]);
            tch::no_grad(|| sac.actor.deterministic(&s)).double_value(&[0, 0])
        });
    }
    total / n as f64
}

#[test]
fn sac_swings_the_pendulum_up_within_15000_steps() {
    tch::manual_seed(0);
    tch::set_num_threads(1);
    let cfg = SacConfig {
        hidden: vec![64, 64],
        lr: 1e-3,
        batch: 128,
        replay_capacity: 20_000,
        initial_random_steps: 1_000,
        alpha: 0.2,
        ..Default::default()
    };
    let mut sac = Sac::new(3, &[-MAX_TORQUE as f32], &[MAX_TORQUE as f32], cfg.clone()).unwrap();
    let before = evaluate(&sac, 5);
    let mut rb = Replay::new(cfg.replay_capacity, 3, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut torch_rng = ChaCha8Rng::seed_from_u64(11);
    let norm = Standardizer::identity(3);
    let mut env = Pendulum::new(42);
    let mut obs = env.reset();
    let total = 15_000u64;
    for k in 0..total {
        let a = if k < cfg.initial_random_steps {
            let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            (2.0 * u - 1.0) * MAX_TORQUE
        } else {
            let s = Tensor::from_slice(&f32s(&obs)).view([1, 3]);
            let (a, _, _, _) = tch::no_grad(|| sac.actor.sample(&s));
            a.double_value(&[0, 0])
        };
        let step = env.step(a);
        // Pendulum never terminates: the 200-step limit is a truncation, so the target bootstraps.
        rb.push(
            &f32s(&obs),
            &[a as f32],
            step.reward as f32,
            &f32s(&step.obs),
            false,
        );
        obs = if step.truncated {
            env.reset()
        } else {
            step.obs
        };
        if k >= cfg.initial_random_steps {
            let idx =
                rb.sample_indices(cfg.batch, cfg.cer, |n| (rng.next_u64() % n as u64) as usize);
            sac.update(&rb.batch(&idx, &norm), &mut torch_rng);
        }
    }
    let after = evaluate(&sac, 10);
    eprintln!("Pendulum-v1: mean return {after:.1} after {total} steps (untrained {before:.1})");
    assert!(before < -1_000.0, "the untrained policy: {before}");
    assert!(
        after >= -200.0,
        "SAC after {total} steps: mean return {after} (untrained {before})"
    );
}
