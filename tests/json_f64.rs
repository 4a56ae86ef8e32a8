//! A checkpoint's `state.json` holds f64 state (the observation statistics, the partial loss row) that a
//! resumed run must read back bit for bit: serde_json parses floats exactly only with its
//! `float_roundtrip` feature (Cargo.toml). Without it some values come back one ulp off, and a resumed
//! run drifts from the uninterrupted one a few thousand steps later.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

#[test]
fn f64_values_survive_a_json_round_trip_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut off = Vec::new();
    for i in 0..200_000 {
        // Values of every magnitude (random bit patterns) and of the sizes statistics take.
        let x = if i % 2 == 0 {
            f64::from_bits(rng.next_u64())
        } else {
            (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 1e4 - 5e3
        };
        if !x.is_finite() {
            continue;
        }
        let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
        if back.to_bits() != x.to_bits() {
            off.push(x);
        }
    }
    assert!(
        off.is_empty(),
        "{} values came back changed, e.g. {:?}",
        off.len(),
        &off[..off.len().min(5)]
    );
}
