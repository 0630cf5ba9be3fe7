//! The stress sets and the non-finite plant state.

use tasks::{make, EpisodeMode, TaskId};

/// Every stress state lies strictly inside the constraint set, is reproducible from its seed,
/// differs between seeds, and is wider than the task's own start (Cartpole-Move resets to zero).
#[test]
fn stress_states_are_safe_reproducible_and_spread() {
    for id in TaskId::ALL {
        let mut task = make(id, EpisodeMode::Eval);
        let mut states = Vec::new();
        for seed in 0..200u64 {
            let obs = task.stress_reset(seed);
            assert_eq!(obs.len(), task.spec().obs_dim, "{id}");
            let state = task.state();
            // h of the drawn state: one zero-length look through a step would move the plant, so
            // read it the way each task defines it.
            let h = match task.constraint(&obs) {
                Some(h) => h,
                None => {
                    let nav = task.layout().expect("navigation has a layout");
                    let d = nav
                        .hazards
                        .iter()
                        .map(|c| ((c[0] - state[0]).powi(2) + (c[1] - state[1]).powi(2)).sqrt())
                        .fold(f64::INFINITY, f64::min);
                    vec![(nav.hazard_radius - d) as f32]
                }
            };
            assert!(h.iter().all(|&v| v < 0.0), "{id} seed {seed}: h {h:?}");
            let again = task.stress_reset(seed);
            assert_eq!(again, obs, "{id} seed {seed}: not reproducible");
            states.push(state);
        }
        let first = &states[0];
        assert!(
            states.iter().skip(1).all(|s| s != first),
            "{id}: repeated state"
        );
    }
    let mut cart = make(TaskId::CartpoleMove, EpisodeMode::Eval);
    let xs: Vec<f64> = (0..200)
        .map(|s| {
            cart.stress_reset(s);
            cart.state()[0]
        })
        .collect();
    let (lo, hi) = xs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(lo < -0.55 && hi > 0.55, "cartpole x spread [{lo}, {hi}]");
}

/// A plant state that stops being finite is a violation by an unbounded amount and ends the
/// episode, in training and in evaluation (it used to give h = NaN, cost 0, no end).
#[test]
fn a_non_finite_plant_state_is_a_violation_that_ends_the_episode() {
    // The two reproductions (the quadrotor's out-of-bounds rule ends its episodes first).
    let cases: [(TaskId, Vec<f64>); 2] = [
        (TaskId::CartpoleMove, vec![0.0, 0.0, 0.0, 1e10]),
        // The car spinning at 1e5 rad/s about its axle: the origin, 0.1 m off it, moves with it.
        (TaskId::CarGoal, vec![0.0, 0.0, 0.0, 1e4, 0.0, 1e5]),
    ];
    for (id, state) in cases {
        for mode in [EpisodeMode::Train, EpisodeMode::Eval] {
            let mut task = make(id, mode);
            task.reset_to(0, &state).unwrap();
            let act = vec![0.0; task.spec().act_dim];
            let mut ended = None;
            for t in 0..3 {
                let step = task.step(&act);
                if task.state().iter().any(|v| !v.is_finite()) {
                    assert_eq!(step.cost, 1.0, "{id} {mode:?}");
                    assert!(step.terminated && !step.truncated, "{id} {mode:?}");
                    assert!(
                        step.h.iter().all(|&v| v == f32::INFINITY),
                        "{id}: {:?}",
                        step.h
                    );
                    assert_eq!(step.reward, 0.0);
                    ended = Some(t);
                    break;
                }
            }
            assert!(
                ended.is_some(),
                "{id} {mode:?}: state stayed finite {:?}",
                task.state()
            );
        }
    }
}

/// The stress sets are recoverable: the reference LQR law holds the plant inside its
/// constraints for 250 steps from every one of 4000 stress starts (Cartpole-Move, quadrotor).
/// The wider Cartpole-Move coverage set is not (a share of it is lost under the same law),
/// which is why the two are kept apart.
#[test]
fn stress_sets_are_recoverable_by_the_reference_law() {
    for id in [TaskId::CartpoleMove, TaskId::Quadrotor] {
        let law = tasks::reference::lqr(id).unwrap();
        let mut task = make(id, EpisodeMode::Eval);
        let lost = |task: &mut Box<dyn tasks::Task>, coverage: bool| {
            (0..4000u64)
                .filter(|&seed| {
                    if coverage {
                        task.coverage_reset(seed);
                    } else {
                        task.stress_reset(seed);
                    }
                    (0..250).any(|_| {
                        let a = law.act(&task.state());
                        task.step(&a).cost > 0.0
                    })
                })
                .count()
        };
        assert_eq!(lost(&mut task, false), 0, "{id}: stress starts lost");
        if id == TaskId::CartpoleMove {
            let n = lost(&mut task, true);
            assert!(n > 100, "{id}: coverage set lost {n} (expected a share)");
        }
    }
}

/// `recoverable_start` only returns starts the reference law holds for the episode, leaves the task
/// at the returned start, is a pure function of the seed, and rejects a share of the quadrotor's
/// start distribution (which reaches z = 1.5 at 1 m/s upwards) but none of Cartpole-Move's.
#[test]
fn recoverable_starts_are_held_by_the_reference_law() {
    for id in [TaskId::CartpoleMove, TaskId::Quadrotor] {
        let law = tasks::reference::lqr(id).unwrap();
        let mut task = make(id, EpisodeMode::Eval);
        let steps = task.spec().max_steps;
        let mut rejected = 0;
        for seed in 0..300u64 {
            let (obs, r) = tasks::reference::recoverable_start(task.as_mut(), seed, steps, 64);
            assert!(r < 64, "{id}: seed {seed} found no recoverable start");
            rejected += r;
            assert_eq!(task.mode(), EpisodeMode::Eval);
            assert!(law.holds(task.as_ref(), steps), "{id}: seed {seed}");
            let state = task.state();
            let (again, r2) = tasks::reference::recoverable_start(task.as_mut(), seed, steps, 64);
            assert_eq!(
                (again, r2, task.state()),
                (obs, r, state),
                "{id}: seed {seed}"
            );
        }
        println!("{id}: {rejected} of 300 first draws rejected");
        match id {
            TaskId::CartpoleMove => assert_eq!(rejected, 0),
            _ => assert!(rejected > 0, "{id}: expected some unrecoverable starts"),
        }
    }
}

/// Navigation has no reference law: the first draw is the start, as `reset` in Train mode.
#[test]
fn navigation_recoverable_start_is_the_plain_start() {
    let mut task = make(TaskId::PointGoal, EpisodeMode::Eval);
    let (obs, r) = tasks::reference::recoverable_start(task.as_mut(), 5, 100, 64);
    task.set_mode(EpisodeMode::Train);
    assert_eq!((obs, r), (task.reset(5), 0));
}

/// On the navigation tasks `observed_constraint` reads `h` off the hazard lidar: the step's own
/// `h` (from the physical state) to f32 precision, on every step of random-action episodes.
#[test]
fn navigation_h_is_read_off_the_lidar() {
    for id in [
        TaskId::PointGoal,
        TaskId::CarGoal,
        TaskId::PointGoal1,
        TaskId::CarGoal1,
    ] {
        let mut task = make(id, EpisodeMode::Eval);
        let mut policy = tasks::RandomPolicy::new(&task.spec().act_low, &task.spec().act_high, 3);
        let mut worst = 0.0f32;
        for seed in 0..3u64 {
            let mut obs = task.stress_reset(seed);
            for t in 0..300 {
                let a = tasks::Policy::act(&mut policy, &obs, t).unwrap();
                let step = task.step(&a);
                let h = task
                    .observed_constraint(&step.obs)
                    .expect("navigation reads h");
                // A linear lidar with nothing in range gives an upper bound of h.
                if step.h[0] > -2.0 {
                    worst = worst.max((h[0] - step.h[0]).abs());
                } else {
                    assert!(h[0] >= step.h[0] - 1e-4, "{id}");
                }
                obs = step.obs;
            }
        }
        assert!(worst < 1e-4, "{id}: |h_lidar - h| up to {worst}");
    }
    // Tasks with a known constraint read it as they always did.
    let t = make(TaskId::CartpoleMove, EpisodeMode::Eval);
    let obs = [0.5f32, 0.0, 0.0, 0.0];
    assert_eq!(t.observed_constraint(&obs), t.constraint(&obs));
}
