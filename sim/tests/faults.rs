//! Motor faults: the per-motor efficiency in the motor model, the seeded fault schedule, and their
//! configuration.

use std::sync::Arc;

mod common;
use common::{bits, fly_pattern};

use gustpilot_sim::{
    Command, ConfigError, FaultConfig, FaultConfigError, FieldSource, InitialState,
    RandomGustConfig, Sim, SimConfig, SimError, SimModel, VehicleState,
};

fn sim_with(cfg: &SimConfig, seed: u64) -> Sim {
    let init = InitialState {
        position_enu: [250.0, 0.0, 10.0],
        ..Default::default()
    };
    Sim::new(Arc::new(SimModel::new(cfg).unwrap()), &init, seed).unwrap()
}

fn busy_config() -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.wind.field = Some(FieldSource::Hemicyl);
    cfg.wind.random_gusts = Some(RandomGustConfig::default());
    cfg
}

fn hover_for(sim: &mut Sim, seconds: f64) {
    let cmd = Command::Attitude(sim.hover_command());
    sim.step_for(&cmd, seconds).unwrap();
}

fn tilt_rad(s: &VehicleState) -> f64 {
    let [r, p, _] = s.euler_rpy();
    r.hypot(p)
}

#[test]
fn a_motor_off_loses_altitude_and_rotates_the_vehicle_where_nominal_holds() {
    let cfg = SimConfig::default();
    let mut nominal = sim_with(&cfg, 0);
    let mut failed = sim_with(&cfg, 0);
    failed.set_motor_efficiency(0, 0.0).unwrap();
    assert_eq!(failed.motor_efficiency(), &[0.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
    hover_for(&mut nominal, 1.0);
    hover_for(&mut failed, 1.0);
    let (n, f) = (nominal.state(), failed.state());
    assert!((n.position_enu.z - 10.0).abs() < 0.01, "nominal holds");
    assert!(tilt_rad(n) < 1e-6 && n.omega_flu.norm() < 1e-6);
    assert!(
        f.position_enu.z < 10.0 - 0.3,
        "falls: z {}",
        f.position_enu.z
    );
    assert!(tilt_rad(f) > 0.2, "tilts: {} rad", tilt_rad(f));
    assert!(f.omega_flu.z.abs() > 0.1, "yaws: {} rad/s", f.omega_flu.z);
    // The motor spins down; the controller still commands it (no reallocation).
    assert!(f.rotor_speeds()[0] < 1.0, "{}", f.rotor_speeds()[0]);
    assert!(f.rotor_command_rad_s[0] > 100.0);
}

#[test]
fn a_reduced_efficiency_scales_the_thrust_and_restoring_brings_the_motor_back() {
    let mut sim = sim_with(&SimConfig::default(), 0);
    let cmd = Command::RotorSpeeds([500.0; 8]);
    sim.set_motor_efficiency(2, 0.5).unwrap();
    sim.step_for(&cmd, 0.5).unwrap();
    let w = sim.state().rotor_speeds().to_vec();
    // Steady state of the lag towards sqrt(e) x the command: thrust k_T w^2 is e x nominal.
    assert!((w[2] - 500.0 * 0.5f64.sqrt()).abs() < 1e-3, "{w:?}");
    assert!(
        w.iter()
            .enumerate()
            .all(|(i, &v)| i == 2 || (v - 500.0).abs() < 1e-3)
    );
    assert_eq!(sim.state().rotor_command_rad_s[2], 500.0);
    sim.set_motor_efficiency(2, 1.0).unwrap();
    sim.step_for(&cmd, 0.5).unwrap();
    assert!((sim.state().rotor_speeds()[2] - 500.0).abs() < 1e-3);
    assert_eq!(sim.motor_efficiency(), &[1.0; 6]);
}

#[test]
fn bad_motor_indices_and_efficiencies_are_refused_and_nothing_changes() {
    let mut sim = sim_with(&SimConfig::default(), 0);
    sim.set_motor_efficiency(1, 0.25).unwrap();
    assert_eq!(
        sim.set_motor_efficiency(6, 0.0),
        Err(SimError::Motor {
            rotor: 6,
            rotors: 6
        })
    );
    for e in [-0.5, 1.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            sim.set_motor_efficiency(0, e),
            Err(SimError::Efficiency(_))
        ));
    }
    assert_eq!(sim.motor_efficiency(), &[1.0, 0.25, 1.0, 1.0, 1.0, 1.0]);
    // A reset restores every motor.
    sim.reset(&InitialState::default(), 1).unwrap();
    assert_eq!(sim.motor_efficiency(), &[1.0; 6]);
}

#[test]
fn nominal_efficiencies_are_the_model_without_faults_bit_for_bit() {
    let cfg = busy_config();
    let mut plain = sim_with(&cfg, 42);
    let mut touched = sim_with(&cfg, 42);
    for i in 0..6 {
        touched.set_motor_efficiency(i, 1.0).unwrap();
    }
    let a = fly_pattern(&mut plain, 20.0);
    let b = fly_pattern(&mut touched, 20.0);
    for (sa, sb) in a.iter().zip(&b) {
        assert_eq!(bits(sa), bits(sb));
    }
    // No fault is the default, and a config without one writes no `faults` table.
    assert!(cfg.faults.is_none());
    assert!(!toml::to_string(&cfg).unwrap().contains("faults"));
}

fn faulty_config() -> SimConfig {
    let mut cfg = busy_config();
    cfg.faults = FaultConfig {
        motor: Some(3),
        efficiency: 0.0,
        at_s: [2.0, 6.0],
    };
    cfg
}

#[test]
fn a_scheduled_fault_sets_in_at_its_seeded_time_and_replays_bit_for_bit() {
    let cfg = faulty_config();
    let model = Arc::new(SimModel::new(&cfg).unwrap());
    let init = InitialState {
        position_enu: [250.0, 0.0, 10.0],
        ..Default::default()
    };
    let mut a = Sim::new(model.clone(), &init, 7).unwrap();
    let mut b = Sim::new(model.clone(), &init, 7).unwrap();
    let fault = a.scheduled_fault().unwrap();
    assert_eq!(fault.rotor, 2);
    assert_eq!(fault.efficiency, 0.0);
    assert!((2.0..6.0).contains(&fault.time_s), "{}", fault.time_s);
    let ta = fly_pattern(&mut a, 12.0);
    let tb = fly_pattern(&mut b, 12.0);
    for (sa, sb) in ta.iter().zip(&tb) {
        assert_eq!(bits(sa), bits(sb));
    }
    assert_eq!(a.motor_efficiency()[2], 0.0);
    // Until the fault the flight is the nominal one, bit for bit; after it, it is not. The gusts
    // and the field of the seed are the same either way (the fault time has a stream of its own).
    let mut nominal = sim_with(&busy_config(), 7);
    let tn = fly_pattern(&mut nominal, 12.0);
    let mut diverged = false;
    for (sa, sn) in ta.iter().zip(&tn) {
        assert_eq!(sa.wind_force_enu, sn.wind_force_enu);
        if sa.time_s < fault.time_s {
            assert_eq!(bits(sa), bits(sn), "t = {}", sa.time_s);
        } else if sa.time_s > fault.time_s + 0.5 {
            diverged |= bits(sa) != bits(sn);
        }
    }
    assert!(diverged);
    // A reset restores the motors and draws the episode's fault anew: the same seed, the same
    // episode; another seed, another fault time.
    a.reset(&init, 7).unwrap();
    assert_eq!(a.motor_efficiency(), &[1.0; 6]);
    assert_eq!(a.scheduled_fault(), Some(fault));
    let tc = fly_pattern(&mut a, 12.0);
    assert_eq!(bits(ta.last().unwrap()), bits(tc.last().unwrap()));
    a.reset(&init, 8).unwrap();
    assert_ne!(a.scheduled_fault().unwrap().time_s, fault.time_s);
}

#[test]
fn the_faults_table_parses_and_its_errors_are_typed() {
    let cfg =
        SimConfig::from_toml_str("[faults]\nmotor = 3\nefficiency = 0.5\nat_s = [1.0, 2.0]\n")
            .unwrap();
    assert_eq!(
        cfg.faults,
        FaultConfig {
            motor: Some(3),
            efficiency: 0.5,
            at_s: [1.0, 2.0]
        }
    );
    let round = SimConfig::from_toml_str(&toml::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(round, cfg);
    let fault = |text: &str| match SimConfig::from_toml_str(text) {
        Err(ConfigError::Fault(e)) => e,
        other => panic!("{text}: {other:?}"),
    };
    assert_eq!(
        fault("[faults]\nmotor = 7\n"),
        FaultConfigError::Motor {
            motor: 7,
            rotors: 6
        }
    );
    assert_eq!(
        fault("[faults]\nmotor = 0\n"),
        FaultConfigError::Motor {
            motor: 0,
            rotors: 6
        }
    );
    assert_eq!(
        fault("[faults]\nmotor = 1\nefficiency = 1.5\n"),
        FaultConfigError::Efficiency(1.5)
    );
    assert_eq!(
        fault("[faults]\nmotor = 1\nat_s = [3.0, 1.0]\n"),
        FaultConfigError::Window { lo: 3.0, hi: 1.0 }
    );
    assert_eq!(
        fault("[faults]\nat_s = [-1.0, 1.0]\n"),
        FaultConfigError::Window { lo: -1.0, hi: 1.0 }
    );
    let e = SimConfig::from_toml_str("[faults]\nmotors = 3\n").unwrap_err();
    assert!(matches!(e, ConfigError::Toml(_)), "{e}");
    let e = SimConfig::from_toml_str("[faults]\nmotor = -1\n").unwrap_err();
    assert!(matches!(e, ConfigError::Toml(_)), "{e}");
    let e = SimConfig::from_toml_str("[faults]\nmotor = 2\nefficiency = 2.0\n").unwrap_err();
    assert!(e.to_string().contains("faults.efficiency"), "{e}");
}

#[test]
fn the_example_files_faults_block_parses_once_uncommented() {
    let text = include_str!("../../config/sim.example.toml");
    let block: String = text
        .lines()
        .skip_while(|l| !l.starts_with("# [faults]"))
        .take_while(|l| l.starts_with("# "))
        .map(|l| format!("{}\n", &l[2..]))
        .collect();
    assert!(block.starts_with("[faults]\nmotor = 3"), "{block}");
    let cfg = SimConfig::from_toml_str(&block).unwrap();
    assert_eq!(cfg.faults.motor, Some(3));
    assert_eq!(cfg.faults.schedule(5).unwrap().time_s, 0.0);
}
