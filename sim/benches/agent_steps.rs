//! Agent steps per second on one core: each agent step is 0.05 s of simulated time (5 controller ticks)
//! at the default physics step, with the hemicyl wind field and random gusts on, with the `lee-gust`
//! scenario's wind (field, 3-D gusts, Dryden turbulence), and in calm air.
//!
//! `cargo bench -p gustpilot-sim --bench agent_steps`

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gustpilot_sim::{
    AttitudeCommand, Command, DrydenConfig, FieldSource, InitialState, RandomGustConfig, Sim,
    SimConfig, SimModel,
};

fn config(field: bool, gusts: bool, turbulence: bool) -> SimConfig {
    let mut cfg = SimConfig::default();
    if field {
        cfg.wind.field = Some(FieldSource::Hemicyl);
    }
    if gusts {
        cfg.wind.random_gusts = Some(RandomGustConfig::default());
    }
    if turbulence {
        let g = cfg
            .wind
            .random_gusts
            .get_or_insert_with(RandomGustConfig::default);
        g.elevation_deg = Some([-90.0, 90.0]);
        cfg.wind.dryden = Some(DrydenConfig::default());
    }
    cfg
}

fn bench_agent_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("agent_step_0.05s");
    group.throughput(Throughput::Elements(1));
    for (name, field, gusts, turbulence) in [
        ("hemicyl+gusts", true, true, false),
        ("hemicyl+3d-gusts+dryden", true, true, true),
        ("calm", false, false, false),
    ] {
        let model =
            Arc::new(SimModel::new(&config(field, gusts, turbulence)).expect("valid config"));
        // Episodes of 300 agent steps from the paper's start height, in the ridge's lee.
        let init = InitialState {
            position_enu: [260.0, 0.0, 3.0],
            ..Default::default()
        };
        let mut sim = Sim::new(model, &init, 1).expect("valid initial state");
        let hover = sim.hover_command();
        let mut k: u64 = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                if k.is_multiple_of(300) {
                    sim.reset(&init, k).expect("valid initial state");
                }
                let t = (k % 300) as f64 * 0.05;
                let cmd = AttitudeCommand {
                    roll_rad: 0.05 * (0.7 * t).sin(),
                    pitch_rad: 0.05 * (1.1 * t).cos(),
                    yaw_rate_rad_s: 0.0,
                    thrust_n: hover.thrust_n * (1.0 + 0.02 * (0.9 * t).sin()),
                };
                k += 1;
                black_box(sim.step_for(&Command::Attitude(cmd), 0.05).expect("finite"))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_agent_steps);
criterion_main!(benches);
