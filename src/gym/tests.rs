use super::*;
use crate::eval::run_episode;
use crate::policy::net::PolicyNet;
use crate::policy::{self, ControllerChoice};
use crate::scenario::Preset;
use crate::task::episode_set;

fn scenario() -> Scenario {
    Preset::LeeGust.scenario()
}

fn opts(task: GymTask, area: Area) -> GymOptions {
    GymOptions {
        task,
        area,
        d_reached_m: None,
        max_steps: None,
    }
}

fn shipped(kind: ControllerChoice) -> PolicyNet {
    let rel = kind.default_policy_path().expect("a learned controller");
    PolicyNet::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel))
        .expect("the shipped policy loads")
}

/// Flies one episode of `env` with the network deciding every `every` steps, as `Learned` does.
fn fly(env: &mut TaskEnv, net: &PolicyNet, every: usize) -> (u32, f64, Outcome) {
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(None, &mut obs).expect("reset");
    let mut action = Vec::new();
    let mut total = 0.0;
    for k in 0.. {
        if k % every == 0 {
            action = net.act(&obs);
        }
        let s = env.step(&action, &mut obs).expect("step");
        total += s.reward;
        if s.outcome.is_done() {
            return (env.episode().steps, total, s.outcome);
        }
    }
    unreachable!()
}

#[test]
fn an_env_seeded_with_the_eval_seed_flies_the_evaluation_set_in_order() {
    let s = scenario();
    let mut env = TaskEnv::in_process(&s, &opts(GymTask::Mf, Area::Eval)).unwrap();
    env.seed(s.eval_seed);
    let mut obs = vec![0.0; env.obs_dim()];
    for spec in episode_set(s.eval_seed, 4, &s.task.evaluation_area) {
        env.reset(None, &mut obs).unwrap();
        assert_eq!(env.episode().target, spec.target);
    }
    assert_eq!(env.rules().max_steps, s.task.eval_max_steps);
    assert_eq!(env.rules().d_reached, s.task.eval_d_reached_m);
}

#[test]
fn a_policy_flown_through_the_env_scores_as_in_the_evaluation() {
    let s = scenario();
    for (kind, task) in [
        (ControllerChoice::Mf, GymTask::Mf),
        (ControllerChoice::Lb, GymTask::Lb),
        (ControllerChoice::Direct, GymTask::Direct),
    ] {
        let net = shipped(kind);
        let every: usize = net
            .metadata
            .get("decision_steps")
            .map_or(1, |v| v.parse().unwrap());
        let specs = episode_set(s.eval_seed, 2, &s.task.evaluation_area);
        let mut env = TaskEnv::in_process(&s, &opts(task, Area::Eval)).unwrap();
        env.seed(s.eval_seed);
        let mut backend = InProcess::new(&s).unwrap();
        for spec in &specs {
            let mut pol = policy::build(kind, None, &s).unwrap();
            let want = run_episode(
                &mut backend,
                pol.as_mut(),
                spec,
                &s,
                s.task.eval_d_reached_m,
                s.task.eval_max_steps,
                false,
            )
            .unwrap();
            let (steps, total, outcome) = fly(&mut env, &net, every);
            assert_eq!(
                (steps, total.to_bits(), outcome),
                (want.steps, want.total_reward.to_bits(), want.outcome),
                "{kind:?} episode {}",
                spec.index
            );
        }
    }
}

#[test]
fn bad_actions_are_refused_and_change_nothing() {
    let s = scenario();
    let o = opts(GymTask::Mf, Area::Train);
    let mut a = TaskEnv::in_process(&s, &o).unwrap();
    let mut b = TaskEnv::in_process(&s, &o).unwrap();
    let (mut oa, mut ob) = (vec![0.0; a.obs_dim()], vec![0.0; b.obs_dim()]);
    let hover = [0.0, 0.0, s.mf_limits.hover_thrust_n()];
    assert!(matches!(
        a.step(&hover, &mut oa),
        Err(GymError::NeedsReset(_))
    ));
    a.reset(None, &mut oa).unwrap();
    b.reset(None, &mut ob).unwrap();
    assert!(matches!(
        a.step(&[0.0, 0.0], &mut oa),
        Err(GymError::ActionShape {
            got: 2,
            expected: 3,
            ..
        })
    ));
    assert!(matches!(
        a.step(&[f64::NAN, 0.0, 10.0], &mut oa),
        Err(GymError::NonFinite(_))
    ));
    assert!(matches!(
        a.step(&[0.0, f64::INFINITY, 10.0], &mut oa),
        Err(GymError::NonFinite(_))
    ));
    let (sa, sb) = (
        a.step(&hover, &mut oa).unwrap(),
        b.step(&hover, &mut ob).unwrap(),
    );
    assert_eq!(sa, sb);
    assert_eq!(oa, ob);
}

#[test]
fn a_step_after_the_end_needs_a_reset() {
    let s = scenario();
    let mut o = opts(GymTask::Mf, Area::Train);
    o.max_steps = Some(3);
    let mut env = TaskEnv::in_process(&s, &o).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(None, &mut obs).unwrap();
    let hover = [0.0, 0.0, s.mf_limits.hover_thrust_n()];
    let last = (0..3).map(|_| env.step(&hover, &mut obs).unwrap()).last();
    assert!(last.unwrap().truncated());
    assert!(!last.unwrap().terminated());
    assert!(matches!(
        env.step(&hover, &mut obs),
        Err(GymError::NeedsReset("truncated"))
    ));
    env.reset(None, &mut obs).unwrap();
    assert!(env.step(&hover, &mut obs).is_ok());
}

#[test]
fn options_out_of_range_are_refused() {
    let s = scenario();
    for (d, steps) in [
        (Some(f64::NAN), None),
        (Some(0.0), None),
        (Some(8.0), None),
        (None, Some(0)),
    ] {
        let o = GymOptions {
            d_reached_m: d,
            max_steps: steps,
            ..opts(GymTask::Lb, Area::Train)
        };
        assert!(
            matches!(TaskEnv::in_process(&s, &o), Err(GymError::Invalid(_))),
            "{d:?} {steps:?}"
        );
    }
    assert!("pid".parse::<GymTask>().is_err());
    assert!("nowhere".parse::<Area>().is_err());
    assert!("final".parse::<AutoReset>().is_err());
}

/// A deterministic action per env and step, inside the MF box.
fn action(i: usize, k: usize, hover: f64) -> [f64; 3] {
    let x = ((i * 7 + k * 3) % 11) as f64 / 10.0 - 0.5;
    [0.2 * x, -0.1 * x, hover * (1.0 + 0.3 * x)]
}

#[test]
fn a_batch_steps_each_env_as_it_would_step_alone() {
    let s = scenario();
    let mut o = opts(GymTask::Mf, Area::Train);
    o.max_steps = Some(40);
    let n = 5;
    let hover = s.mf_limits.hover_thrust_n();
    let seeds: Vec<Option<u64>> = (0..n as u64).map(|i| Some(100 + i)).collect();
    for mode in [AutoReset::NextStep, AutoReset::SameStep] {
        let mut batch: Vec<Vec<f64>> = Vec::new();
        for threads in [1, 2] {
            let mut v = VecTaskEnv::in_process(&s, &o, n, mode, threads).unwrap();
            assert_eq!(v.threads(), threads);
            let mut log = v.reset(Some(&seeds), None).unwrap().obs.clone();
            for k in 0..100 {
                let acts: Vec<f64> = (0..n).flat_map(|i| action(i, k, hover)).collect();
                let out = v.step(&acts).unwrap();
                log.extend(&out.obs);
                log.extend(&out.reward);
                log.extend(out.terminated.iter().map(|&t| f64::from(u8::from(t))));
                log.extend(out.truncated.iter().map(|&t| f64::from(u8::from(t))));
            }
            batch.push(log);
        }
        assert_eq!(batch[0], batch[1], "{mode:?}: 1 vs 2 threads");

        // The same envs alone, with the autoreset done by hand.
        let d = 6 * crate::task::MF_OBS;
        let mut alone: Vec<TaskEnv> = (0..n)
            .map(|_| TaskEnv::in_process(&s, &o).unwrap())
            .collect();
        let mut obs = vec![0.0; n * d];
        for (i, e) in alone.iter_mut().enumerate() {
            e.seed(100 + i as u64);
            e.reset(None, &mut obs[i * d..(i + 1) * d]).unwrap();
        }
        let mut log = obs.clone();
        let mut ended_in_batch = 0;
        for k in 0..100 {
            let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            for (i, e) in alone.iter_mut().enumerate() {
                let row = &mut obs[i * d..(i + 1) * d];
                if mode == AutoReset::NextStep && e.episode().outcome.is_done() {
                    e.reset(None, row).unwrap();
                    continue;
                }
                let st = e.step(&action(i, k, hover), row).unwrap();
                (rew[i], term[i]) = (st.reward, f64::from(u8::from(st.terminated())));
                trunc[i] = f64::from(u8::from(st.truncated()));
                if st.outcome.is_done() {
                    ended_in_batch += 1;
                    if mode == AutoReset::SameStep {
                        e.reset(None, row).unwrap();
                    }
                }
            }
            log.extend(&obs);
            log.extend(&rew);
            log.extend(&term);
            log.extend(&trunc);
        }
        assert!(ended_in_batch >= n, "{mode:?}: every env ended an episode");
        assert_eq!(batch[0], log, "{mode:?}: batch vs alone");
    }
}

#[test]
fn same_step_autoreset_keeps_the_last_observation() {
    let s = scenario();
    let mut o = opts(GymTask::Lb, Area::Train);
    o.max_steps = Some(2);
    let mut v = VecTaskEnv::in_process(&s, &o, 2, AutoReset::SameStep, 1).unwrap();
    v.reset(Some(&[Some(1), Some(2)]), None).unwrap();
    let zero = vec![0.0; 2 * v.act_dim()];
    let first = v.step(&zero).unwrap().obs.clone();
    let d = v.obs_dim();
    let out = v.step(&zero).unwrap().clone();
    assert!(out.truncated.iter().all(|&t| t));
    // The final observation follows on from the first step's; the returned one is a fresh episode's
    // first (its three history blocks equal, its differences zero).
    assert_ne!(out.final_obs, out.obs);
    assert_ne!(&out.final_obs[..d], &first[..d]);
    let fresh = &out.obs[..d];
    let block = d / 6;
    assert_eq!(fresh[..block], fresh[block..2 * block]);
    assert!(fresh[3 * block..].iter().all(|&x| x == 0.0));
    assert!(v.envs().iter().all(|e| e.episode().steps == 0));
}

#[test]
fn a_batch_refuses_bad_actions_before_stepping_any_env() {
    let s = scenario();
    let o = opts(GymTask::Mf, Area::Train);
    let mut v = VecTaskEnv::in_process(&s, &o, 3, AutoReset::NextStep, 1).unwrap();
    assert!(matches!(
        VecTaskEnv::in_process(&s, &o, 0, AutoReset::NextStep, 1),
        Err(GymError::Invalid(_))
    ));
    v.reset(None, None).unwrap();
    assert!(matches!(v.step(&[0.0; 8]), Err(GymError::Invalid(_))));
    let mut acts = vec![0.0; 9];
    acts[7] = f64::NAN;
    assert!(matches!(v.step(&acts), Err(GymError::NonFinite(_))));
    assert!(v.envs().iter().all(|e| e.episode().steps == 0));
    assert!(matches!(
        v.reset(Some(&[None]), None),
        Err(GymError::Invalid(_))
    ));
}

#[test]
fn the_direct_task_sees_no_absolute_position_and_its_critic_sees_the_wind() {
    let s = scenario();
    let mut env = TaskEnv::in_process(&s, &opts(GymTask::Direct, Area::Eval)).unwrap();
    assert_eq!(env.obs_dim(), 6 * crate::task::DIRECT_OBS);
    let (lo, hi) = env.action_bounds();
    // The PID's box (the bounds pass through f32, as a policy file holds them).
    assert!((hi[2] - s.limits.max_thrust_n()).abs() < 1e-5);
    assert!((lo[0] + s.limits.max_tilt_rad).abs() < 1e-6);
    env.seed(3);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(None, &mut obs).unwrap();
    let hover = [0.0, 0.0, s.limits.hover_thrust_n()];
    for _ in 0..40 {
        env.step(&hover, &mut obs).unwrap();
    }
    // The error block is clipped: a 20-50 m target reads as at most 1 (5 m) per axis.
    assert!(obs[11..14].iter().all(|v| v.abs() <= 1.0));
    let p = env.privileged();
    let wind = env.wind().unwrap();
    assert!(wind.iter().any(|w| *w != 0.0), "lee-gust blows");
    let w = crate::task::to_heading(wind, env.vehicle().euler[2]);
    assert!((p[0] - w[0] / 10.0).abs() < 1e-12);
    let v = env.vehicle();
    let t = env.episode().target;
    let e = crate::task::to_heading(
        [v.pos[0] - t[0], v.pos[1] - t[1], v.pos[2] - t[2]],
        v.euler[2],
    );
    assert!((p[6] - e[0] / 20.0).abs() < 1e-12);
    // The wind force is the gusts' (zero between them): some step of some episode meets one.
    let mut seen = false;
    'episodes: for _ in 0..20 {
        env.reset(None, &mut obs).unwrap();
        for _ in 0..1000 {
            let st = env.step(&hover, &mut obs).unwrap();
            if env.privileged()[3..6].iter().any(|f| *f != 0.0) {
                seen = true;
                break 'episodes;
            }
            if st.outcome.is_done() {
                break;
            }
        }
    }
    assert!(seen, "the gusts' force is seen");
}
