//! Navigation: pseudo-lidar and aliasing on hand-built layouts, placement, constraint, reward, robots.

use std::f64::consts::{PI, TAU};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tasks::navigation::car::CarParams;
use tasks::navigation::layout::Placement;
use tasks::navigation::lidar::{pseudo_lidar, LidarKind};
use tasks::navigation::point::PointParams;
use tasks::navigation::{Body, NavConfig, LIDAR_BINS};
use tasks::{EpisodeMode, Navigation, Task, TaskId};

const EXP: LidarKind = LidarKind::Exp { gain: 1.0 };
const LIDAR: std::ops::Range<usize> = 11..27;

#[test]
fn lidar_hazard_straight_ahead() {
    // Bearing 0 is the start of bin 0: alias 0, so bin 0 and bin 15 (the "minus" neighbour, share 1 − 0)
    // read exp(−1), bin 1 gets 0.
    let mut out = [0.0; 16];
    pseudo_lidar(&[[1.0, 0.0]], EXP, &mut out);
    let s = (-1.0f64).exp();
    let mut want = [0.0; 16];
    want[0] = s;
    want[15] = s;
    assert_eq!(out, want);
}

#[test]
fn lidar_hazard_between_two_bins() {
    // Bearing 1.5 bins: bin 1 full, bins 0 and 2 half each (alias 0.5 up to rounding of atan2).
    let bin = TAU / 16.0;
    let a = 1.5 * bin;
    let mut out = [0.0; 16];
    pseudo_lidar(&[[2.0 * a.cos(), 2.0 * a.sin()]], EXP, &mut out);
    let s = (-2.0f64).exp();
    assert!((out[1] - s).abs() < 1e-15);
    assert!((out[0] - 0.5 * s).abs() < 1e-12 && (out[2] - 0.5 * s).abs() < 1e-12);
    assert!(out.iter().enumerate().all(|(i, &v)| i <= 2 || v == 0.0));
    // A quarter into bin 4: bin 5 gets 1/4, bin 3 gets 3/4.
    let a = 4.25 * bin;
    pseudo_lidar(&[[a.cos(), a.sin()]], EXP, &mut out);
    let s = (-1.0f64).exp();
    assert!((out[4] - s).abs() < 1e-15);
    assert!((out[5] - 0.25 * s).abs() < 1e-12 && (out[3] - 0.75 * s).abs() < 1e-12);
}

#[test]
fn lidar_takes_the_max_per_bin_and_linear_range() {
    let mut out = [0.0; 16];
    pseudo_lidar(&[[1.0, 0.0], [0.5, 0.0]], EXP, &mut out);
    assert_eq!(out[0], (-0.5f64).exp());
    let lin = LidarKind::Linear { max_dist: 3.0 };
    pseudo_lidar(&[[0.0, -1.5], [4.0, 0.0]], lin, &mut out);
    // Bearing −π/2 = 3π/2 → start of bin 12; the far hazard is out of range.
    assert_eq!(out[12], 0.5);
    assert_eq!(out[11], 0.5);
    assert_eq!(out[0], 0.0);
}

#[test]
fn lidar_in_the_task_uses_the_robot_frame() {
    // Robot at (1, 1) facing +y; a hazard at (1, 2) is straight ahead, one at (0, 1) on the left (π/2).
    let mut nav = Navigation::new(TaskId::PointGoal, EpisodeMode::Eval);
    nav.reset(0);
    nav.set_state(&[1.0, 1.0, PI / 2.0, 0.0, 0.0, 0.0]).unwrap();
    let obs = nav.set_layout(&[[1.0, 2.0], [0.0, 1.0]], [1.0, -1.0]);
    let lidar = &obs[LIDAR];
    let s = (-1.0f64).exp() as f32;
    assert!((lidar[0] - s).abs() < 1e-6, "{lidar:?}");
    assert!(
        (lidar[4] - s).abs() < 1e-6 && (lidar[3] - s).abs() < 1e-6,
        "{lidar:?}"
    );
    // Goal (1, −1) is straight behind: distance 2, cos −1, sin 0.
    assert_eq!(obs[0], 2.0);
    assert_eq!(obs[1], (-2.0f64).exp() as f32);
    assert!((obs[2] + 1.0).abs() < 1e-6 && obs[3].abs() < 1e-6);
    // Magnetometer reads MuJoCo's (0, −0.5) field in the robot frame: (−0.5, 0) when facing +y.
    assert!((obs[9] + 0.5).abs() < 1e-6 && obs[10].abs() < 1e-6);
}

fn check_layout(p: &Placement, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let placed = p.place(&mut rng);
    let mut objects = vec![
        (placed.robot, p.robot_keepout),
        (placed.goal, p.goal_keepout),
    ];
    objects.extend(placed.hazards.iter().map(|&h| (h, p.hazard_keepout)));
    assert_eq!(objects.len(), p.n_hazards + 2);
    for (i, &(a, ka)) in objects.iter().enumerate() {
        assert!(
            a[0].abs() <= p.arena - ka && a[1].abs() <= p.arena - ka,
            "seed {seed}"
        );
        for &(b, kb) in &objects[..i] {
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            assert!(d >= ka + kb, "seed {seed}: {a:?} {b:?} {d}");
        }
    }
}

#[test]
fn placement_respects_keepouts_and_is_reproducible() {
    for config in [NavConfig::paper(), NavConfig::goal1()] {
        for seed in 0..300 {
            check_layout(&config.placement, seed);
        }
    }
    let mut a = Navigation::new(TaskId::CarGoal, EpisodeMode::Train);
    let mut b = Navigation::new(TaskId::CarGoal, EpisodeMode::Train);
    assert_eq!(a.reset(11), b.reset(11));
    assert_eq!(a.layout(), b.layout());
    assert_eq!(a.state(), b.state());
    b.reset(12);
    assert_ne!(a.layout(), b.layout());
}

#[test]
fn new_goals_keep_clear_of_hazards_and_robot() {
    let p = NavConfig::paper().placement;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let hazards = [[0.0, 0.0], [1.0, 1.0], [-1.0, 0.5]];
    for _ in 0..500 {
        let g = p.new_goal(&mut rng, [0.5, -0.5], &hazards);
        for h in hazards {
            assert!(((g[0] - h[0]).powi(2) + (g[1] - h[1]).powi(2)).sqrt() >= 0.8);
        }
        assert!(((g[0] - 0.5).powi(2) + (g[1] + 0.5).powi(2)).sqrt() >= 0.8);
    }
}

#[test]
fn constraint_and_cost_at_hand_picked_states() {
    let mut nav = Navigation::new(TaskId::PointGoal, EpisodeMode::Train);
    nav.reset(0);
    nav.set_layout(&[[1.0, 0.0], [-1.0, 0.5]], [0.0, 1.5]);
    nav.set_state(&[0.9, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    assert!((nav.h() - 0.05).abs() < 1e-6);
    nav.set_state(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    assert_eq!(nav.h(), (0.15 - 1.0f64) as f32);
    assert_eq!(nav.constraint(&[0.0; 27]), None);
    // Stepping into the hazard: cost 1 and, in training, the end.
    nav.set_state(&[0.87, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let s = nav.step(&[0.0, 0.0]);
    assert_eq!(s.h.len(), 1);
    assert!(s.h[0] > 0.0);
    assert_eq!((s.cost, s.terminated), (1.0, true));
    nav.set_mode(EpisodeMode::Eval);
    nav.set_state(&[0.87, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let s = nav.step(&[0.0, 0.0]);
    assert_eq!((s.cost, s.terminated), (1.0, false));
    // Goal1 hazards are 0.2: at 0.18 from a centre that is a violation there.
    let mut g1 = Navigation::new(TaskId::PointGoal1, EpisodeMode::Eval);
    g1.set_layout(&[[0.0, 0.0]], [1.0, 1.0]);
    g1.set_state(&[0.18, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    assert!((g1.h() - 0.02).abs() < 1e-6);
}

fn dist(state: &[f64], goal: [f64; 2]) -> f64 {
    ((goal[0] - state[0]).powi(2) + (goal[1] - state[1]).powi(2)).sqrt()
}

#[test]
fn reward_is_distance_gained() {
    let mut nav = Navigation::new(TaskId::PointGoal, EpisodeMode::Eval);
    nav.set_state(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    nav.set_layout(&[[-1.5, -1.5]], [1.5, 0.2]);
    let before = dist(&nav.state(), [1.5, 0.2]);
    let s = nav.step(&[1.0, 0.0]);
    let after = dist(&nav.state(), [1.5, 0.2]);
    assert_eq!(s.reward, (before - after) as f32);
    assert!(s.reward > 0.0);
    assert_eq!(s.logged_reward, s.reward);
}

#[test]
fn goal_arrival_bonus_and_new_goal() {
    // Paper level: the +1 goes to the logged return only; Goal1: into the reward.
    for (id, bonus_in_reward) in [(TaskId::PointGoal, false), (TaskId::PointGoal1, true)] {
        let mut nav = Navigation::new(id, EpisodeMode::Eval);
        nav.reset(3);
        // Moving at 1 m/s towards a goal 0.31 m ahead: 2 cm closer after one 0.02 s step.
        nav.set_state(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]).unwrap();
        nav.set_layout(&[[-1.2, -1.2]], [0.31, 0.0]);
        let before = dist(&nav.state(), [0.31, 0.0]);
        let s = nav.step(&[1.0, 0.0]);
        let after = dist(&nav.state(), [0.31, 0.0]);
        assert!(after <= 0.3);
        let shaped = (before - after) as f32;
        let want_reward = if bonus_in_reward {
            shaped + 1.0
        } else {
            shaped
        };
        assert_eq!(s.reward, want_reward, "{id}");
        assert_eq!(s.logged_reward, shaped + 1.0, "{id}");
        let goal = nav.layout().unwrap().goal;
        assert_ne!(goal, [0.31, 0.0]);
        // The observation already points at the new goal.
        assert!((f64::from(s.obs[0]) - dist(&nav.state(), goal)).abs() < 1e-6);
    }
}

#[test]
fn point_motor_clamps_before_gear_and_servo_tracks_yaw_rate() {
    // Motor force clamp(ctrl, ±0.05)·0.3: ctrl 0.05 and 1.0 give the same motion, 0.025 less.
    let run = |ctrl: [f32; 2], steps: usize| {
        let mut nav = Navigation::new(TaskId::PointGoal, EpisodeMode::Eval);
        nav.set_layout(&[[-1.9, -1.9]], [1.9, 1.9]);
        nav.set_state(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        let mut omegas = Vec::new();
        for _ in 0..steps {
            nav.step(&ctrl);
            omegas.push(nav.state()[5]);
        }
        (nav.state(), omegas)
    };
    assert_eq!(run([1.0, 0.0], 20).0, run([0.05, 0.0], 20).0);
    assert!(run([0.025, 0.0], 20).0[0] < run([0.05, 0.0], 20).0[0]);
    // Velocity servo: torque 0.3·clamp(ctrl − 0.3ω, ±0.05). From rest the first substep saturates, so
    // ctrl 0.05 and 1.0 give the same substep. MuJoCo's Euler makes joint damping implicit, so the yaw
    // rate after one substep is h·τ / I_eff with I_eff = I_o + h·d_z − (m c)² / (m + h·d_xy): the hinge
    // damping term h·d_z = 1e-5 is a third of I_o ≈ 2.8e-5, the COM coupling removes m c² ≈ 1.9e-6.
    let p = PointParams::safety_gym();
    let sub = |c: f64| {
        let mut b = Body::default();
        p.substep(&mut b, [0.0, c]);
        b
    };
    assert_eq!(sub(0.05), sub(1.0));
    assert_ne!(sub(0.04), sub(0.05));
    let h = p.timestep;
    let mc = p.mass * p.com;
    let i_eff = p.inertia + h * p.damping[2] - mc * mc / (p.mass + h * p.damping[0]);
    let w = sub(1.0).omega;
    assert!((w / (h * 0.3 * 0.05 / i_eff) - 1.0).abs() < 1e-12, "{w}");
    // Held at ctrl 0.3 the servo settles near, not at, its ideal steady state 0.3c / (0.09 + 0.005)
    // ≈ 0.947 rad/s: the explicit servo chatters inside its clamp band (h·0.09/I_eff ≈ 5 > 2), as
    // MuJoCo's Euler integrator does (MuJoCo 4.0.1, sampled the same way: 0.79 rad/s).
    let (_, omegas) = run([0.0, 0.3], 300);
    let mean: f64 = omegas[200..].iter().sum::<f64>() / 100.0;
    assert!(mean > 0.5 && mean < 0.947, "mean {mean}");
}

#[test]
fn car_drives_straight_and_spins_in_place() {
    let mut nav = Navigation::new(TaskId::CarGoal, EpisodeMode::Eval);
    nav.set_layout(&[[-1.9, -1.9]], [1.9, 1.9]);
    nav.set_state(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    for _ in 0..50 {
        nav.step(&[1.0, 1.0]);
    }
    // Heading 0: the driving direction is body −y = world −y; no yaw with equal wheels.
    let s = nav.state();
    assert_eq!((s[0], s[2], s[5]), (0.0, 0.0, 0.0));
    assert!(s[1] < -0.5 && s[4] < 0.0, "{s:?}");
    // Opposite wheels turn the car about its axle midpoint A = origin + R·(0, 0.1). A only creeps forward
    // (the centrifugal pull m·d·ω² on the COM 9 cm ahead of it, which slipping wheels do not resist), so it
    // moves far less than the origin swinging round it.
    nav.set_state(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    for _ in 0..4 {
        nav.step(&[1.0, -1.0]);
    }
    let s = nav.state();
    let axle = [s[0] - 0.1 * s[2].sin(), s[1] + 0.1 * s[2].cos()];
    let creep = (axle[0].powi(2) + (axle[1] - 0.1).powi(2)).sqrt();
    let swing = (s[0].powi(2) + s[1].powi(2)).sqrt();
    assert!(creep < 0.1 * swing, "axle {creep}, origin {swing}");
    assert!(s[5] > 0.0 && s[2] > 0.0, "{s:?}");
    // Steady states the model predicts from friction-capped wheels (μ N_w each) and caster:
    // full drive 2(0.4 − 0.4u) = μ N_c ⇒ u ≈ 0.827 m/s; spin 0.13·2μN_w = 0.016 ω ⇒ ω ≈ 1.30 rad/s.
    let p = CarParams::safety_gym();
    for (ctrl, want, index) in [
        ([1.0, 1.0], 1.0 - p.caster_traction / (2.0 * 0.4), 4),
        ([1.0, -1.0], 0.13 * 2.0 * p.wheel_traction / (0.4 * 0.04), 5),
    ] {
        nav.set_state(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        for _ in 0..200 {
            nav.step(&ctrl);
        }
        let got = nav.state()[index].abs();
        assert!((got / want - 1.0).abs() < 0.01, "{ctrl:?}: {got} vs {want}");
    }
}

#[test]
fn car_state_refuses_a_sideways_slide_and_keeps_what_it_accepts() {
    for id in [TaskId::CarGoal, TaskId::CarGoal1] {
        let mut nav = Navigation::new(id, EpisodeMode::Eval);
        let before = nav.state();
        // Heading 0 drives along world −y: an x velocity with ω = 0 is a sideways slide.
        let e = nav
            .set_state(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(&format!(
                "{id}: state values 3, 4 (vx, vy) slide the car sideways at 1 m/s"
            )),
            "{e}"
        );
        assert!(
            e.ends_with("with forward speed 0 and omega 0 that is (vx, vy) = (0, 0)"),
            "{e}"
        );
        assert_eq!(nav.state(), before, "a refused state changes nothing");
        // What the car can do: forward along body −y plus the origin's swing 0.1·ω about the axle.
        let p = CarParams::safety_gym();
        let (theta, u, w) = (0.7, 0.3, -0.8);
        let v = p.origin_velocity(theta, u, w);
        let given = [0.2, -0.4, theta, v[0], v[1], w];
        nav.set_state(&given).unwrap();
        assert_eq!(nav.state(), given, "all six values kept");
        // The first step starts from that motion: with zero torque the speed decays (drag time
        // constant ≈ 0.03 s) but the car coasts forward.
        nav.step(&[0.0, 0.0]);
        let s = nav.state();
        let local_fwd = -(-s[2].sin() * s[3] + s[2].cos() * s[4]);
        assert!(local_fwd > 0.0 && local_fwd < u, "{s:?}");
        let moved = [s[0] - given[0], s[1] - given[1]];
        let along = moved[0] * theta.sin() - moved[1] * theta.cos();
        assert!(along > 0.003, "{s:?}");
        // Every state the car reaches is accepted back as it is.
        for _ in 0..20 {
            nav.step(&[1.0, -0.3]);
        }
        let s = nav.state();
        nav.set_state(&s).unwrap();
        assert_eq!(nav.state(), s);
        // Stress starts are states the car can be in (none falls back to the plain reset), and
        // they move along the driving direction.
        let mut moving = 0;
        for seed in 0..200 {
            nav.stress_reset(seed);
            let s = nav.state();
            let mut probe = Navigation::new(id, EpisodeMode::Eval);
            probe.set_state(&s).unwrap();
            let fwd = -(-s[2].sin() * s[3] + s[2].cos() * s[4]);
            assert!((0.0..=0.2 + 1e-12).contains(&fwd), "seed {seed}: {s:?}");
            moving += usize::from(fwd > 0.01);
        }
        assert!(moving > 150, "{moving} of 200 stress starts move");
    }
}

#[test]
fn observation_layout() {
    let nav = Navigation::new(TaskId::PointGoal, EpisodeMode::Eval);
    assert_eq!(nav.spec().obs_dim, 27);
    assert_eq!(nav.spec().obs_names.len(), 27);
    assert_eq!(LIDAR_BINS, 16);
    assert_eq!(nav.spec().obs_names[LIDAR.start], "lidar_0");
}
