//! One full SAC update (original SAC: policy, Q1, Q2, V and the Polyak target; batch 256 with CER,
//! 2 x 256 Leaky ReLU, Adam) at the paper's sizes, and of SAC v2, at one torch thread count; beside
//! it, the same update in its reference form (`UpdateForm::Reference`, each loss on its own) and the
//! floor: just the update's matrix products (`Sac::update_matmuls`) at their exact shapes and
//! layouts, through libtorch's sgemm (`mm_out` into preallocated results). Batches come from a
//! filled replay, standardised into one reused batch, as in training.
//!
//! `SAC_BENCH_THREADS=1 cargo bench --features train --bench sac_update` and the same with 2: one
//! thread count per process (changing libtorch's OpenMP pool inside one process skewed the numbers
//! that followed). Without the variable, 2. `tools/bench/sac-update.sh` runs both and the PyTorch
//! mirror and prints the ratios.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use gustpilot::agent::matmul::{MatMul, Operands};
use gustpilot::agent::random::uniform_index;
use gustpilot::agent::{Batch, Noise, Replay, Sac, SacConfig, Standardizer, UpdateForm, Variant};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use tch::{Device, Kind, Tensor};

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

/// Operands and a result for each product, laid out as autograd has them.
fn operands(list: &[MatMul]) -> Vec<(Tensor, Tensor, Tensor)> {
    let o = (Kind::Float, Device::Cpu);
    list.iter()
        .map(|p| {
            let (a, b) = match p.operands {
                // x [m, k] times W^T, W stored [n, k].
                Operands::Forward => (
                    Tensor::randn([p.m, p.k], o),
                    Tensor::randn([p.n, p.k], o).tr(),
                ),
                // g^T with g stored [k, m], times x [k, n].
                Operands::WeightGrad => (
                    Tensor::randn([p.k, p.m], o).tr(),
                    Tensor::randn([p.k, p.n], o),
                ),
                Operands::InputGrad => (Tensor::randn([p.m, p.k], o), Tensor::randn([p.k, p.n], o)),
            };
            (a, b, Tensor::zeros([p.m, p.n], o))
        })
        .collect()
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
            tch::manual_seed(0);
            let cfg = SacConfig {
                variant,
                ..Default::default()
            };
            let low = vec![-1.0f32; act];
            let high = vec![1.0f32; act];
            let mut sac = Sac::new(obs, &low, &high, cfg.clone()).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let tag = format!("{name}/{variant:?}/{threads}t").to_lowercase();
            for (form, label) in [
                (UpdateForm::Fused, "update"),
                (UpdateForm::Reference, "reference"),
            ] {
                let mut batch = Batch::zeros(cfg.batch, obs, act);
                g.bench_function(format!("{label}/{tag}"), |b| {
                    b.iter(|| {
                        let idx =
                            rb.sample_indices(cfg.batch, true, |n| uniform_index(&mut rng, n));
                        rb.batch_into(&idx, &norm, &mut batch);
                        let noise = Noise::draw(&mut rng, cfg.batch, act, variant);
                        black_box(sac.update_in(&batch, &noise, form))
                    })
                });
            }
            let list = sac.update_matmuls(cfg.batch);
            let gflop: f64 = list.iter().map(MatMul::flop).sum::<f64>() / 1e9;
            eprintln!(
                "sgemm_floor/{tag}: {} matrix products, {gflop:.3} GFLOP per update",
                list.len()
            );
            let ops = operands(&list);
            g.bench_function(format!("sgemm_floor/{tag}"), |b| {
                b.iter(|| {
                    for (a, m, out) in &ops {
                        let _ = black_box(a.mm_out(out, m));
                    }
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
