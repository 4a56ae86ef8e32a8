//! The task end to end: the PID reaches a target, both backends give the same episode, an evaluation
//! repeats exactly, learned controllers load and fly from a policy file.

use std::net::SocketAddr;
use std::time::Duration;

use gustpilot::control::{ControlLimits, LowLevel};
use gustpilot::env::{Backend, InProcess, OverMavlink};
use gustpilot::eval::{self, run_episode};
use gustpilot::policy::ControllerChoice;
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{Agent, FixedPid, LbAgent, LearningBased, ModelFree, Policy};
use gustpilot::scenario::Scenario;
use gustpilot::task::{EpisodeSpec, LB_OBS, MF_OBS};
use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, FlightMode};
use gustpilot_bridge::vehicle::{Clock, LinkConfig, VehicleConfig, VehicleThread};

fn spec(target: [f64; 3], gust_seed: u64) -> EpisodeSpec {
    EpisodeSpec {
        index: 0,
        target,
        gust_seed,
    }
}

#[test]
fn the_fixed_pid_reaches_a_target_in_calm_air() {
    let sc = Scenario::paper_literal().calm_twin();
    let mut env = InProcess::new(&sc).unwrap();
    let mut pid = FixedPid::new(&sc.limits);
    let r = run_episode(
        &mut env,
        &mut pid,
        &spec([12.0, -8.0, 6.0], 0),
        &sc,
        1.0,
        1000,
        true,
    )
    .unwrap();
    assert!(r.success(), "{r:?}");
    assert!(r.final_distance_m <= 1.0);
    let traj = r.trajectory.unwrap();
    assert_eq!(traj.len() as u32, r.steps + 1);
    assert!(
        (traj[0].pos[2] - 3.0).abs() < 1e-3,
        "starts at 3 m: {:?}",
        traj[0].pos
    );
}

#[test]
fn the_lb_agent_with_zero_increments_flies_exactly_as_the_fixed_pid() {
    // LB differs from the PID only through the policy's tau increments (the ablation example and
    // its "all frozen" row rely on this).
    let sc = Scenario::paper_literal();
    let target = [-30.0, 25.0, 12.0];
    let (mut env_pid, mut env_lb) = (InProcess::new(&sc).unwrap(), InProcess::new(&sc).unwrap());
    let start = [0.0, 0.0, sc.task.start_altitude_m];
    let (mut o_pid, mut o_lb) = (
        env_pid.reset(start, 7).unwrap(),
        env_lb.reset(start, 7).unwrap(),
    );
    let mut pid = FixedPid::new(&sc.limits);
    let mut lb = LbAgent::new(&sc.limits);
    pid.reset(&o_pid, target);
    lb.reset(&o_lb, target);
    let dt = sc.task.agent_dt_s;
    for step in 0..400 {
        if step > 0 {
            lb.observe(&o_lb, target);
        }
        let a = pid.act(&o_pid, target, dt);
        let b = lb.apply(&[0.0; 9], &o_lb, target, dt);
        assert_eq!(a, b, "step {step}");
        o_pid = env_pid.step(&a).unwrap();
        o_lb = env_lb.step(&b).unwrap();
    }
    assert!(
        o_lb.pos[0] < -5.0,
        "the vehicle flew towards the target: {:?}",
        o_lb.pos
    );
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A lockstep vehicle thread on loopback and the environment connected to it (armed, OFFBOARD).
fn lockstep_vehicle(sc: &Scenario) -> (VehicleThread, OverMavlink, std::net::UdpSocket) {
    let client_port = free_port();
    let client_addr: SocketAddr = format!("127.0.0.1:{client_port}").parse().unwrap();
    let gcs_sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let gcs = LinkConfig {
        local: "127.0.0.1:0".parse().unwrap(),
        remote: gcs_sink.local_addr().unwrap(),
    };
    let offboard = LinkConfig {
        local: "127.0.0.1:0".parse().unwrap(),
        remote: client_addr,
    };
    let ap_cfg = AutopilotConfig {
        origin_enu: sc.origin_enu,
        start_altitude_m: sc.task.start_altitude_m,
        ..Default::default()
    };
    let cfg = VehicleConfig {
        clock: Clock::Lockstep {
            agent_period_s: 0.05,
        },
        ..Default::default()
    };
    let ap = Autopilot::new(&ap_cfg, sc.sim.clone()).unwrap();
    let vehicle = VehicleThread::spawn(gcs, offboard, ap, cfg).unwrap();
    let remote_env =
        OverMavlink::connect(client_addr, &sc.limits, Duration::from_secs(10)).unwrap();
    (vehicle, remote_env, gcs_sink)
}

/// A crash disarms the vehicle; the next episode's reset re-arms it in OFFBOARD and it starts at
/// hover, in process and over MAVLink alike (bit for bit).
#[test]
fn after_a_crash_the_next_episode_starts_armed_at_hover_on_both_backends() {
    let mut sc = Scenario::paper_literal();
    // Limits wide enough to fly into the ground: nearly no thrust, steep roll.
    sc.limits.max_tilt_rad = 1.2;
    sc.limits.max_descent_accel_m_s2 = 9.0;
    let crash = LowLevel {
        roll_rad: 1.2,
        pitch_rad: 0.0,
        thrust_n: 0.0,
    };
    let hover = LowLevel {
        roll_rad: 0.0,
        pitch_rad: 0.0,
        thrust_n: sc.limits.hover_thrust_n(),
    };
    let fly = |env: &mut dyn Backend| -> Vec<[f64; 3]> {
        env.reset([0.0, 0.0, 3.0], 5).unwrap();
        for _ in 0..60 {
            env.step(&crash.clamp(&sc.limits)).unwrap();
        }
        let mut obs = env.reset([0.0, 0.0, 3.0], 6).unwrap();
        let mut track = vec![obs.pos];
        for _ in 0..40 {
            obs = env.step(&hover).unwrap();
            track.push(obs.pos);
        }
        track
    };
    let mut local = InProcess::new(&sc).unwrap();
    let a = fly(&mut local);
    assert!(local.autopilot().armed() && local.autopilot().mode() == FlightMode::Offboard);
    let z_end = a.last().unwrap()[2];
    assert!(
        (z_end - 3.0).abs() < 0.3,
        "after the crash the vehicle hovers again: z = {z_end}"
    );
    let (vehicle, mut remote, sink) = lockstep_vehicle(&sc);
    let b = fly(&mut remote);
    vehicle.stop().unwrap();
    drop(sink);
    for (p, q) in a.iter().zip(&b) {
        for i in 0..3 {
            assert_eq!(p[i].to_bits(), q[i].to_bits(), "{p:?} vs {q:?}");
        }
    }
}

#[test]
fn one_seed_gives_the_same_episodes_in_process_and_over_mavlink() {
    same_episodes_in_process_and_over_mavlink(&Scenario::paper_literal());
}

#[test]
fn the_turbulent_3d_wind_of_lee_gust_is_the_same_over_mavlink() {
    same_episodes_in_process_and_over_mavlink(&Scenario::lee_gust());
}

fn same_episodes_in_process_and_over_mavlink(sc: &Scenario) {
    let sc = sc.clone();
    let episodes = eval::evaluation_episodes(&sc, Some(3));
    // In process.
    let mut env = InProcess::new(&sc).unwrap();
    let mut pid = FixedPid::new(&sc.limits);
    let local: Vec<_> = episodes
        .iter()
        .map(|e| run_episode(&mut env, &mut pid, e, &sc, 1.0, 300, false).unwrap())
        .collect();
    // Over MAVLink, through a lockstep vehicle on loopback.
    let (vehicle, mut remote_env, gcs_sink) = lockstep_vehicle(&sc);
    let mut pid = FixedPid::new(&sc.limits);
    let remote: Vec<_> = episodes
        .iter()
        .map(|e| run_episode(&mut remote_env, &mut pid, e, &sc, 1.0, 300, false).unwrap())
        .collect();
    vehicle.stop().unwrap();
    drop(gcs_sink);
    for (a, b) in local.iter().zip(&remote) {
        assert_eq!(a.steps, b.steps);
        assert_eq!(a.outcome, b.outcome);
        assert_eq!(
            a.total_reward.to_bits(),
            b.total_reward.to_bits(),
            "bit-identical rewards"
        );
        assert_eq!(a.final_distance_m.to_bits(), b.final_distance_m.to_bits());
    }
}

#[test]
fn an_evaluation_repeats_exactly_with_one_seed() {
    let sc = Scenario::paper_literal();
    let episodes = eval::evaluation_episodes(&sc, Some(6));
    let run = || {
        let rs = eval::run_parallel(
            &episodes,
            &sc,
            2,
            |_| false,
            || Ok((InProcess::new(&sc)?, FixedPid::new(&sc.limits))),
            || {},
        )
        .unwrap();
        eval::summarize("pid", &rs)
    };
    let a = run();
    let b = run();
    assert_eq!(a, b);
    assert_eq!(a.episodes, 6);
    // Another episode seed gives other episodes.
    let mut sc2 = sc.clone();
    sc2.eval_seed += 1;
    let other = eval::evaluation_episodes(&sc2, Some(6));
    assert_ne!(other[0].target, episodes[0].target);
}

fn write_policy(
    kind: ControllerChoice,
    obs: usize,
    act: usize,
    low: Vec<f32>,
    high: Vec<f32>,
) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("gustpilot-policy-{}-{kind}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("policy.safetensors");
    PolicyNet::random(kind, obs, act, &[32, 32], 7, low, high)
        .save(&path)
        .unwrap();
    path
}

#[test]
fn learned_controllers_load_a_policy_file_and_fly_within_their_limits() {
    let sc = Scenario::paper_literal();
    let lim = ControlLimits::default();
    let lb_path = write_policy(
        ControllerChoice::Lb,
        6 * LB_OBS,
        9,
        vec![-0.01; 9],
        vec![0.01; 9],
    );
    let mg = lim.hover_thrust_n() as f32;
    let a = lim.max_tilt_rad as f32;
    let mf_path = write_policy(
        ControllerChoice::Mf,
        6 * MF_OBS,
        3,
        vec![-a, -a, mg],
        vec![a, a, mg + 3.0 * lim.mass_kg as f32],
    );
    let mut env = InProcess::new(&sc).unwrap();
    let mut lb = LearningBased::new(PolicyNet::load(&lb_path).unwrap(), &lim).unwrap();
    let r = run_episode(
        &mut env,
        &mut lb,
        &spec([10.0, 10.0, 5.0], 3),
        &sc,
        1.0,
        200,
        false,
    )
    .unwrap();
    assert!(r.steps > 0 && r.total_reward.is_finite());
    // The taus moved, stayed sorted and bounded.
    let taus = lb.taus();
    assert_ne!(
        taus,
        gustpilot::control::PolePlacementPid::nominal().taus(),
        "the policy tuned the poles"
    );
    for axis in taus.chunks(3) {
        assert!(axis[0] >= axis[1] && axis[1] >= axis[2] && axis[2] >= 5e-3 && axis[0] <= 3.0);
    }
    let mut mf = ModelFree::new(PolicyNet::load(&mf_path).unwrap(), &lim).unwrap();
    mf.reset(&Default::default(), [1.0, 1.0, 1.0]);
    let cmd = mf.act(&Default::default(), [1.0, 1.0, 1.0], 0.05);
    assert!(cmd.roll_rad.abs() <= lim.max_tilt_rad + 1e-9 && cmd.thrust_n >= f64::from(mg) - 1e-6);
    let r = run_episode(
        &mut env,
        &mut mf,
        &spec([10.0, 10.0, 5.0], 3),
        &sc,
        1.0,
        200,
        false,
    )
    .unwrap();
    assert!(r.steps > 0 && r.total_reward.is_finite());
    // A policy for the other controller is refused with a clear message.
    let e = LearningBased::new(PolicyNet::load(&mf_path).unwrap(), &lim)
        .err()
        .unwrap();
    assert!(e.to_string().contains("mf"), "{e}");
}

/// The Gymnasium-style env over MAVLink (a `gustpilot sim --lockstep` it starts itself) gives the same
/// observations, rewards and outcomes as in process, bit for bit.
#[test]
fn the_gym_env_over_mavlink_steps_as_in_process() {
    use gustpilot::gym::{Area, GymOptions, GymTask, TaskEnv, Vehicle};
    let sc = Scenario::load("lee-gust").unwrap();
    let opts = GymOptions {
        task: GymTask::Mf,
        area: Area::Train,
        d_reached_m: None,
        max_steps: Some(60),
    };
    let exe = std::path::PathBuf::from(env!("CARGO_BIN_EXE_gustpilot"));
    let mut remote = TaskEnv::over_mavlink(&sc, &opts, &Vehicle::Spawn { exe }).unwrap();
    let mut local = TaskEnv::in_process(&sc, &opts).unwrap();
    let d = local.obs_dim();
    let (mut ol, mut or) = (vec![0.0; d], vec![0.0; d]);
    let hover = sc.mf_limits.hover_thrust_n();
    for seed in [3, 4] {
        local.seed(seed);
        remote.seed(seed);
        local.reset(None, &mut ol).unwrap();
        remote.reset(None, &mut or).unwrap();
        assert_eq!(ol, or);
        for k in 0..60 {
            let x = (k % 7) as f64 / 7.0 - 0.5;
            let a = [0.3 * x, -0.2 * x, hover * (1.0 + 0.4 * x)];
            let (sl, sr) = (
                local.step(&a, &mut ol).unwrap(),
                remote.step(&a, &mut or).unwrap(),
            );
            assert_eq!((sl, &ol), (sr, &or), "seed {seed} step {k}");
            if sl.outcome.is_done() {
                break;
            }
        }
    }
}
