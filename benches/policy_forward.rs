//! The pure-Rust policy forward pass at the paper's sizes (LB: 276 -> 256 -> 256 -> 9; MF: 114 -> ...
//! -> 3), one call on one core.
//!
//! `cargo bench --bench policy_forward`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use gustpilot::policy::ControllerChoice;
use gustpilot::policy::net::PolicyNet;

fn bench(c: &mut Criterion) {
    for (name, kind, obs, act) in [
        ("lb_276x256x256x9", ControllerChoice::Lb, 276, 9),
        ("mf_114x256x256x3", ControllerChoice::Mf, 114, 3),
    ] {
        let net = PolicyNet::random(
            kind,
            obs,
            act,
            &[256, 256],
            1,
            vec![-1.0; act],
            vec![1.0; act],
        );
        let mut scratch = net.scratch();
        let state: Vec<f64> = (0..obs).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut out = vec![0.0; act];
        c.bench_function(name, |b| {
            b.iter(|| {
                net.act_into(black_box(&state), &mut scratch, &mut out);
                black_box(out[0])
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
