//! Helpers shared by the simulator's integration tests.

use gustpilot_sim::{AttitudeCommand, Command, Sim, VehicleState};

/// Every field of a state that a run could change, as bits (for bit-for-bit comparisons).
pub fn bits(s: &VehicleState) -> Vec<u64> {
    let mut v: Vec<u64> = s
        .position_enu
        .iter()
        .chain(s.velocity_enu.iter())
        .chain(s.attitude.coords.iter())
        .chain(s.omega_flu.iter())
        .chain(s.wind_velocity_enu.iter())
        .chain(s.wind_force_enu.iter())
        .chain(s.rotor_speeds().iter())
        .map(|x| x.to_bits())
        .collect();
    v.push(s.time_s.to_bits());
    v
}

/// Flies a fixed pattern of attitude commands around hover for `seconds` (0.05 s steps); the states.
pub fn fly_pattern(sim: &mut Sim, seconds: f64) -> Vec<VehicleState> {
    let hover = sim.hover_command();
    let ticks = (seconds / 0.05).round() as usize;
    (0..ticks)
        .map(|k| {
            let t = k as f64 * 0.05;
            let cmd = AttitudeCommand {
                roll_rad: 0.15 * (0.7 * t).sin(),
                pitch_rad: 0.1 * (1.3 * t).cos(),
                yaw_rate_rad_s: 0.2 * (0.5 * t).sin(),
                thrust_n: hover.thrust_n * (1.0 + 0.05 * (0.9 * t).sin()),
            };
            sim.step_for(&Command::Attitude(cmd), 0.05).unwrap();
            *sim.state()
        })
        .collect()
}
