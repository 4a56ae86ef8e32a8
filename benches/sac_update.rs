//! One full SAC update (original SAC: policy, Q1, Q2, V and the Polyak target; batch 256 with CER,
//! 2 x 256 Leaky ReLU, Adam) at the paper's sizes, with 1 and 2 torch threads. Batches come from a
//! filled replay, standardised, as in training.
//!
//! `SAC_BENCH_THREADS=1 cargo bench --features train --bench sac_update` and the same with 2: one
//! thread count per process (changing libtorch's OpenMP pool inside one process skewed the numbers
//! that followed). Without the variable, 2.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use gustpilot::learn::sac::{Replay, Sac, SacConfig, Standardizer, Variant, uniform_index};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

fn filled(obs: usize, act: usize) -> Replay {
    let mut rb = Replay::new(20_000, obs, act);
    for k in 0..20_000 {
        let s: Vec<f32> = (0..obs)
            .map(|i| ((k * 7 + i) as f32 * 0.013).sin())
            .collect();
        let a: Vec<f32> = (0..act)
            .map(|i| ((k + i) as f32 * 0.31).cos() * 0.9)
            .collect();
        rb.push(&s, &a, (k as f32 * 0.1).sin(), &s, k % 100 == 0);
    }
    rb
}

fn bench(c: &mut Criterion) {
    let threads: i32 = std::env::var("SAC_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    tch::set_num_threads(threads);
    let mut g = c.benchmark_group("sac_update");
    g.sample_size(20).measurement_time(Duration::from_secs(8));
    for (name, obs, act) in [("lb_276_9", 276usize, 9usize), ("mf_114_3", 114, 3)] {
        let rb = filled(obs, act);
        let norm = Standardizer::identity(obs);
        for variant in [Variant::Original, Variant::V2] {
            {
                tch::manual_seed(0);
                let cfg = SacConfig {
                    variant,
                    ..Default::default()
                };
                let low = vec![-1.0f32; act];
                let high = vec![1.0f32; act];
                let mut sac = Sac::new(obs, &low, &high, cfg.clone()).unwrap();
                let mut rng = ChaCha8Rng::seed_from_u64(1);
                let id = format!("{name}/{variant:?}/{threads}t").to_lowercase();
                g.bench_function(id, |b| {
                    b.iter(|| {
                        let idx =
                            rb.sample_indices(cfg.batch, true, |n| uniform_index(&mut rng, n));
                        let batch = rb.batch(&idx, &norm);
                        black_box(sac.update(&batch, &mut rng))
                    })
                });
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
