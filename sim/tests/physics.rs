//! Behaviour of the simulator as a whole: hover, free fall, the attitude loop, wind, gusts, ground,
//! determinism and step-size convergence.

use std::sync::Arc;

mod common;
use common::{bits, fly_pattern};

use gustpilot_sim::{
    AttitudeCommand, Command, FieldSource, GustConfig, InitialState, RandomGustConfig, RotorStart,
    Sim, SimConfig, SimModel, VehicleState,
};
use nalgebra::{UnitQuaternion, Vector3};

fn sim_with(cfg: &SimConfig, init: &InitialState, seed: u64) -> Sim {
    Sim::new(Arc::new(SimModel::new(cfg).unwrap()), init, seed).unwrap()
}

fn calm() -> SimConfig {
    SimConfig::default()
}

fn at(x: f64, y: f64, z: f64) -> InitialState {
    InitialState {
        position_enu: [x, y, z],
        ..Default::default()
    }
}

#[test]
fn hover_holds_altitude_within_1cm_for_10s_in_calm_air() {
    let mut sim = sim_with(&calm(), &at(0.0, 0.0, 3.0), 0);
    let cmd = Command::Attitude(sim.hover_command());
    for _ in 0..1000 {
        sim.step_tick(&cmd).unwrap();
        let s = sim.state();
        assert!(
            (s.position_enu.z - 3.0).abs() < 0.01,
            "z = {}",
            s.position_enu.z
        );
        assert!(s.position_enu.xy().norm() < 0.01);
    }
    assert!((sim.state().time_s - 10.0).abs() < 1e-9);
}

#[test]
fn free_fall_with_rotors_off_matches_g() {
    let cfg = calm();
    let init = InitialState {
        position_enu: [0.0, 0.0, 100.0],
        rotors: RotorStart::Stopped,
        ..Default::default()
    };
    let mut sim = sim_with(&cfg, &init, 0);
    sim.step_for(&Command::STOP, 2.0).unwrap();
    let s = sim.state();
    let g = cfg.gravity_m_s2;
    assert!(
        (s.velocity_enu.z + g * 2.0).abs() < 1e-9,
        "vz {}",
        s.velocity_enu.z
    );
    assert!((s.position_enu.z - (100.0 - 0.5 * g * 4.0)).abs() < 1e-9);
    assert!(s.velocity_enu.xy().norm() < 1e-12);
}

/// Flies `roll`/`pitch` (rad) for 3 s with drag off and returns, per tick, the angle between the body
/// attitude and the attitude RotorS's controller aims for (R_des = Rz(yaw) Rx(roll) Ry(pitch) about the
/// current heading), and between the actual and desired thrust axes.
fn attitude_step(roll: f64, pitch: f64) -> (Vec<f64>, Vec<f64>, Sim) {
    // Rotor drag against the resulting horizontal speed makes a real (RotorS) torque disturbance, so the
    // loop is checked on its own with drag off.
    let mut cfg = calm();
    cfg.airframe.rotor_drag_coefficient = 0.0;
    cfg.airframe.rolling_moment_coefficient = 0.0;
    let mut sim = sim_with(&cfg, &at(0.0, 0.0, 50.0), 0);
    let cmd = AttitudeCommand {
        roll_rad: roll,
        pitch_rad: pitch,
        yaw_rate_rad_s: 0.0,
        thrust_n: sim.hover_command().thrust_n / (roll.cos() * pitch.cos()),
    };
    let (mut att, mut tilt) = (Vec::new(), Vec::new());
    for _ in 0..300 {
        sim.step_tick(&Command::Attitude(cmd)).unwrap();
        let q = sim.state().attitude;
        let r = q.to_rotation_matrix();
        let yaw = r[(1, 0)].atan2(r[(0, 0)]);
        let q_des = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
        att.push(q.angle_to(&q_des));
        tilt.push((q * Vector3::z()).angle(&(q_des * Vector3::z())));
    }
    (att, tilt, sim)
}

fn worst(v: &[f64]) -> f64 {
    v.iter().cloned().fold(0.0, f64::max)
}

#[test]
fn attitude_loop_settles_10_degree_roll_and_pitch_steps_without_steady_state_error() {
    let a = 10f64.to_radians();
    for (roll, pitch) in [(a, 0.0), (0.0, a), (-a, 0.0), (0.0, -a)] {
        let (att, _, sim) = attitude_step(roll, pitch);
        assert!(att[0] > 0.1, "starts far from the target");
        // Settled after 1.5 s: within 0.01 degree and staying there.
        let residual = worst(&att[150..]);
        assert!(
            residual < 0.01f64.to_radians(),
            "({roll}, {pitch}): {} deg",
            residual.to_degrees()
        );
        // Positive FLU pitch accelerates along +x, positive roll along -y.
        let v = sim.state().velocity_enu;
        assert!(v.x * pitch >= 0.0 && v.y * roll <= 0.0, "{v}");
    }
    // Both at once: RotorS builds R_des as Rz Rx Ry but reads the heading as atan2(R10, R00), so the two
    // disagree by about roll*pitch and the weak yaw loop turns the vehicle slowly (a faithful RotorS
    // quirk). The thrust axis, which is what moves the vehicle, still settles on the command.
    let (_, tilt, sim) = attitude_step(a, a);
    let residual = worst(&tilt[150..]);
    assert!(
        residual < 0.2f64.to_radians(),
        "thrust axis off by {} deg",
        residual.to_degrees()
    );
    assert!(sim.state().omega_flu.z.abs() < 0.05, "slow yaw drift only");
}

#[test]
fn hovering_in_the_hemicyl_lee_drifts_downwind() {
    let mut cfg = calm();
    cfg.wind.field = Some(FieldSource::Hemicyl);
    let mut sim = sim_with(&cfg, &at(300.0, 0.0, 10.0), 0);
    let wind = sim.state().wind_velocity_enu;
    assert!(wind.x > 0.5, "the lee at x = 300 blows along +x: {wind}");
    let cmd = Command::Attitude(sim.hover_command());
    sim.step_for(&cmd, 5.0).unwrap();
    let s = sim.state();
    assert!(s.position_enu.x > 300.2, "x = {}", s.position_enu.x);
    assert!(s.velocity_enu.x > 0.0);
    assert!(
        s.velocity_enu.x < s.wind_velocity_enu.x + 0.5,
        "no faster than the wind"
    );
}

fn gust_config(start_s: f64) -> SimConfig {
    let mut cfg = calm();
    cfg.wind.gust = Some(GustConfig {
        start_s,
        duration_s: 1.0,
        force_n: 5.0,
        direction: [1.0, 0.0, 0.0],
    });
    cfg
}

#[test]
fn a_gust_acts_only_inside_its_window() {
    let mut gusty = sim_with(&gust_config(1.0), &at(0.0, 0.0, 10.0), 0);
    let mut still = sim_with(&calm(), &at(0.0, 0.0, 10.0), 0);
    let hover = Command::Attitude(still.hover_command());
    gusty.step_for(&hover, 0.99).unwrap();
    still.step_for(&hover, 0.99).unwrap();
    assert_eq!(gusty.state(), still.state(), "identical before the window");
    let v0 = gusty.state().velocity_enu.x;
    let mut max_force: f64 = 0.0;
    // Through the window [1, 2) s, ending at t = 2 s.
    for _ in 0..101 {
        gusty.step_tick(&hover).unwrap();
        max_force = max_force.max(gusty.state().wind_force_enu.x);
    }
    // The observable wind force is the gust inside the window...
    assert_eq!(max_force, 5.0);
    let dv = gusty.state().velocity_enu.x - v0;
    let impulse = 5.0 * 1.0 / gusty.model().config().airframe.mass_kg;
    assert!(
        dv > 0.8 * impulse && dv <= impulse,
        "dv {dv} vs impulse/m {impulse}"
    );
    // ...and zero after it: only rotor drag acts, slowing the vehicle down.
    assert_eq!(gusty.state().wind_force_enu, Vector3::zeros());
    let mut last = gusty.state().velocity_enu.x;
    for _ in 0..100 {
        gusty.step_tick(&hover).unwrap();
        let v = gusty.state().velocity_enu.x;
        assert!(v < last, "decelerating after the gust");
        last = v;
    }
}

fn busy_config() -> SimConfig {
    let mut cfg = calm();
    cfg.wind.field = Some(FieldSource::Hemicyl);
    cfg.wind.random_gusts = Some(RandomGustConfig::default());
    cfg
}

/// Two simulations of `model` from `init` with `seed` fly 30 s bit for bit alike, and a reset of one
/// replays it; returns the trajectory.
fn assert_replays(model: &Arc<SimModel>, init: &InitialState, seed: u64) -> Vec<VehicleState> {
    let mut a = Sim::new(model.clone(), init, seed).unwrap();
    let mut b = Sim::new(model.clone(), init, seed).unwrap();
    let ta = fly_pattern(&mut a, 30.0);
    let tb = fly_pattern(&mut b, 30.0);
    for (sa, sb) in ta.iter().zip(&tb) {
        assert_eq!(bits(sa), bits(sb));
    }
    // A reset replays the episode exactly, too.
    a.reset(init, seed).unwrap();
    let tc = fly_pattern(&mut a, 30.0);
    assert_eq!(bits(ta.last().unwrap()), bits(tc.last().unwrap()));
    ta
}

#[test]
fn two_runs_with_one_seed_are_bit_identical() {
    let model = Arc::new(SimModel::new(&busy_config()).unwrap());
    let init = at(250.0, 0.0, 3.0);
    let ta = assert_replays(&model, &init, 42);
    // Another seed gives other gusts.
    let mut c = Sim::new(model, &init, 43).unwrap();
    let td = fly_pattern(&mut c, 30.0);
    assert_ne!(bits(ta.last().unwrap()), bits(td.last().unwrap()));
}

#[test]
fn trajectories_converge_as_the_step_shrinks() {
    let run = |dt: f64| {
        let mut cfg = gust_config(1.0);
        cfg.wind.field = Some(FieldSource::Hemicyl);
        cfg.physics_dt_s = dt;
        let mut sim = sim_with(&cfg, &at(260.0, 0.0, 5.0), 0);
        let traj = fly_pattern(&mut sim, 4.0);
        traj.last().unwrap().position_enu
    };
    let reference = run(0.01 / 64.0);
    let errors: Vec<f64> = [0.01, 0.005, 0.0025, 0.00125]
        .iter()
        .map(|&dt| (run(dt) - reference).norm())
        .collect();
    eprintln!("|position error| after 4 s for dt = 0.01, 0.005, 0.0025, 0.00125 s: {errors:?}");
    for w in errors.windows(2) {
        assert!(
            w[1] < 0.7 * w[0],
            "errors must shrink with the step: {errors:?}"
        );
    }
    assert!(
        errors[1] < 1e-3,
        "default step within 1 mm after 4 s: {errors:?}"
    );
}

#[test]
fn the_vehicle_rests_on_the_ground_without_sinking_or_bouncing() {
    let init = InitialState {
        position_enu: [0.0, 0.0, 0.0],
        rotors: RotorStart::Stopped,
        ..Default::default()
    };
    let mut sim = sim_with(&calm(), &init, 0);
    assert!(sim.state().on_ground);
    let weight = sim.hover_command().thrust_n;
    // Motors off, then spinning at 90 % of the hover thrust: still resting, exactly.
    for cmd in [
        Command::STOP,
        Command::Attitude(AttitudeCommand {
            thrust_n: 0.9 * weight,
            ..Default::default()
        }),
    ] {
        for _ in 0..500 {
            let r = sim.step_tick(&cmd).unwrap();
            assert!(r.touchdown.is_none() && !r.liftoff);
            let s = sim.state();
            assert_eq!(s.position_enu, Vector3::zeros());
            assert_eq!(s.velocity_enu, Vector3::zeros());
        }
    }
    // More thrust than weight: it takes off and climbs.
    let climb = Command::Attitude(AttitudeCommand {
        thrust_n: 1.2 * weight,
        ..Default::default()
    });
    let mut lifted = false;
    for _ in 0..100 {
        lifted |= sim.step_tick(&climb).unwrap().liftoff;
    }
    assert!(lifted);
    assert!(sim.state().position_enu.z > 0.1 && !sim.state().on_ground);
}

#[test]
fn hitting_the_ground_hard_is_a_crash_landing_gently_is_not() {
    // Dropped from 5 m with the motors off: about 9.9 m/s at impact.
    let init = InitialState {
        position_enu: [0.0, 0.0, 5.0],
        rotors: RotorStart::Stopped,
        ..Default::default()
    };
    let mut sim = sim_with(&calm(), &init, 0);
    let r = sim.step_for(&Command::STOP, 2.0).unwrap();
    let crash = r.crash.expect("a crash is reported");
    assert!((crash.vertical_speed_m_s - (2.0 * 9.8 * 5.0f64).sqrt()).abs() < 0.1);
    assert!(sim.state().crashed && sim.state().on_ground);
    assert_eq!(sim.state().position_enu.z, 0.0, "consistent afterwards");

    // Descending at about 0.5 m/s: a touchdown, no crash.
    let mut sim = sim_with(&calm(), &at(0.0, 0.0, 1.0), 0);
    let weight = sim.hover_command().thrust_n;
    let mut touchdown = None;
    for _ in 0..1000 {
        let vz = sim.state().velocity_enu.z;
        let thrust = weight + 1.545 * 2.0 * (-0.5 - vz);
        let cmd = Command::Attitude(AttitudeCommand {
            thrust_n: thrust,
            ..Default::default()
        });
        let r = sim.step_tick(&cmd).unwrap();
        if r.touchdown.is_some() {
            touchdown = r.touchdown;
            break;
        }
    }
    let td = touchdown.expect("it lands");
    assert!(!td.crash && td.vertical_speed_m_s < 0.7, "{td:?}");
    assert!(!sim.state().crashed);
}

#[test]
fn a_nan_command_is_refused_and_nothing_moves() {
    let mut sim = sim_with(&calm(), &at(0.0, 0.0, 3.0), 0);
    let before = *sim.state();
    let cmd = Command::Attitude(AttitudeCommand {
        thrust_n: f64::NAN,
        ..Default::default()
    });
    let e = sim.step_tick(&cmd).unwrap_err();
    assert!(e.to_string().contains("thrust_n"), "{e}");
    assert_eq!(*sim.state(), before);
    assert!(
        sim.step_for(&Command::STOP, 0.013).is_err(),
        "not a whole tick"
    );
}

fn turbulent_config() -> SimConfig {
    let mut cfg = busy_config();
    let gusts = cfg.wind.random_gusts.as_mut().unwrap();
    gusts.elevation_deg = Some([-60.0, 60.0]);
    cfg.wind.dryden = Some(gustpilot_sim::DrydenConfig::default());
    cfg
}

#[test]
fn turbulence_and_3d_gusts_replay_bit_for_bit_and_change_the_flight() {
    let model = Arc::new(SimModel::new(&turbulent_config()).unwrap());
    let init = at(250.0, 0.0, 3.0);
    let ta = assert_replays(&model, &init, 42);
    // The turbulence is in the reported wind and moves the vehicle; some gust pushes vertically.
    let plain = Arc::new(SimModel::new(&busy_config()).unwrap());
    let mut p = Sim::new(plain, &init, 42).unwrap();
    let tp = fly_pattern(&mut p, 30.0);
    let dv = ta
        .iter()
        .zip(&tp)
        .map(|(x, y)| (x.wind_velocity_enu - y.wind_velocity_enu).norm())
        .fold(0.0, f64::max);
    assert!(dv > 0.1, "turbulence adds to the wind: {dv}");
    assert!(
        ta.iter().any(|s| s.wind_force_enu.z.abs() > 0.1),
        "3-D gusts"
    );
    assert!(
        tp.iter().all(|s| s.wind_force_enu.z == 0.0),
        "horizontal gusts"
    );
    assert_ne!(bits(ta.last().unwrap()), bits(tp.last().unwrap()));
}

#[test]
fn a_horizontal_schedule_is_unchanged_by_the_new_wind_fields() {
    // `elevation_deg` absent and `field_scale` 1 leave the random stream and the field as they were:
    // the same trajectory as a config that never heard of them, and a scaled field changes it.
    let model = Arc::new(SimModel::new(&busy_config()).unwrap());
    let init = at(250.0, 0.0, 3.0);
    let mut cfg = busy_config();
    cfg.wind.field_scale = 1.0;
    let same = Arc::new(SimModel::new(&cfg).unwrap());
    let ta = fly_pattern(&mut Sim::new(model, &init, 9).unwrap(), 10.0);
    let tb = fly_pattern(&mut Sim::new(same, &init, 9).unwrap(), 10.0);
    assert_eq!(bits(ta.last().unwrap()), bits(tb.last().unwrap()));
    cfg.wind.field_scale = 2.0;
    let scaled = Arc::new(SimModel::new(&cfg).unwrap());
    let plain = Arc::new(SimModel::new(&busy_config()).unwrap());
    let at_start = |m| *Sim::new(m, &init, 9).unwrap().state();
    let ratio =
        at_start(scaled).wind_velocity_enu.norm() / at_start(plain).wind_velocity_enu.norm();
    assert!((ratio - 2.0).abs() < 1e-9, "{ratio}");
}
