//! Quadrotor: hover, thrust limits, reference and start waypoint, reward, constraint, bounds, resets.

use tasks::quadrotor::{
    nearest_waypoint, reference, thrusts, EVAL_START, MASS, THRUST_MAX, THRUST_MIN,
};
use tasks::{EpisodeMode, Quadrotor, Task};

#[test]
fn holds_hover_at_zero_action_from_rest() {
    // T1 + T2 = m·g exactly at a = 0 and sin 0 = 0, so every derivative is exactly zero: the state must
    // not move by a single bit over a whole episode.
    let mut q = Quadrotor::new(EpisodeMode::Eval);
    q.reset(0);
    for _ in 0..360 {
        q.step(&[0.0, 0.0]);
    }
    assert_eq!(q.state(), EVAL_START.to_vec());
}

#[test]
fn thrust_limits_saturate_as_specified() {
    // T_i = (1 + a_i)·m·g/2, motor limits [0.0563, 0.2646] N.
    assert_eq!(thrusts(&[-1.0, -0.6]), [THRUST_MIN, THRUST_MIN]);
    let hover = MASS * 9.8 / 2.0;
    assert_eq!(thrusts(&[0.0, -0.5]), [hover, 0.5 * hover]);
    let top = thrusts(&[1.0, 1.0]);
    assert!((top[0] - THRUST_MAX).abs() < 1e-15 && top[0] <= THRUST_MAX);
    // The lower limit bites below a = 2·0.0563/(m·g) − 1 ≈ −0.5745.
    let edge = 2.0 * THRUST_MIN / (MASS * 9.8) - 1.0;
    assert_eq!(thrusts(&[edge - 1e-3, 0.0])[0], THRUST_MIN);
    assert!(thrusts(&[edge + 1e-3, 0.0])[0] > THRUST_MIN);
    // Out-of-range actions are clipped to [-1, 1] before the thrust map.
    let mut a = Quadrotor::new(EpisodeMode::Eval);
    let mut b = Quadrotor::new(EpisodeMode::Eval);
    a.reset(0);
    b.reset(0);
    assert_eq!(a.step(&[5.0, -5.0]), b.step(&[1.0, -1.0]));
}

#[test]
fn reference_circle_and_nearest_waypoint() {
    let w = 2.0 * std::f64::consts::PI / 6.0;
    assert_eq!(reference(0), [1.0, 0.0, 1.0, w, 0.0, 0.0]);
    assert_eq!(reference(360), reference(0));
    assert_eq!(nearest_waypoint(1.0, 1.0), 0);
    assert_eq!(nearest_waypoint(0.0, 2.0), 90);
    assert_eq!(nearest_waypoint(-1.0, 1.0), 180);
    assert_eq!(nearest_waypoint(0.0, 0.1), 270);
    // reset_to starts the episode at the waypoint nearest the given state.
    let mut q = Quadrotor::new(EpisodeMode::Eval);
    let obs = q.reset_to(0, &[0.0, 0.0, 2.0, 0.0, 0.0, 0.0]).unwrap();
    let next: Vec<f32> = reference(91).iter().map(|&v| v as f32).collect();
    assert_eq!(&obs[6..], &next[..]);
}

#[test]
fn reward_matches_definition_on_a_hover_step() {
    // From (1,0,1,0,0,0) at a = 0 the state stays put; it is scored against waypoint 1 (t = 1/60 s).
    let mut q = Quadrotor::new(EpisodeMode::Eval);
    q.reset(0);
    let s = q.step(&[0.0, 0.0]);
    let w = 2.0 * std::f64::consts::PI / 6.0;
    let t = 1.0 / 60.0;
    let (xr, xdr) = (libm::cos(w * t), -w * libm::sin(w * t));
    let (zr, zdr) = (1.0 + libm::sin(w * t), w * libm::cos(w * t));
    let thrust = MASS * 9.8 / 2.0;
    let r = -((1.0 - xr).abs()
        + 0.1 * xdr.abs()
        + (1.0 - zr).abs()
        + 0.1 * zdr.abs()
        + 1e-4 * 2.0 * thrust * thrust);
    assert_eq!(s.reward, (2.0 * r + 2.0) as f32);
    assert_eq!(s.cost, 0.0);
    assert_eq!(s.h, vec![0.5f32 - 1.0, 1.0f32 - 1.5]);
}

#[test]
fn z_band_constraint_and_modes() {
    for (mode, ends) in [(EpisodeMode::Train, true), (EpisodeMode::Eval, false)] {
        let mut q = Quadrotor::new(mode);
        q.reset(0);
        q.set_state(&[0.0, 0.0, 0.4, 0.0, 0.0, 0.0]).unwrap();
        let s = q.step(&[0.0, 0.0]);
        let z = q.state()[2] as f32;
        assert_eq!(s.h, vec![0.5 - z, z - 1.5]);
        assert_eq!(s.cost, 1.0);
        assert_eq!(s.terminated, ends);
    }
    let q = Quadrotor::new(EpisodeMode::Eval);
    let mut obs = vec![0.0f32; 12];
    obs[2] = 1.6;
    assert_eq!(
        q.constraint(&obs).unwrap(),
        vec![0.5 - 1.6f32, 1.6f32 - 1.5]
    );
}

#[test]
fn out_of_bounds_terminates_even_in_evaluation() {
    for state in [
        [0.0, 0.0, 1.0, 0.0, 1.5, 0.0],
        [5.1, 0.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -5.1, 0.0, 0.0, 0.0],
    ] {
        let mut q = Quadrotor::new(EpisodeMode::Eval);
        q.set_state(&state).unwrap();
        assert!(q.step(&[0.0, 0.0]).terminated, "{state:?}");
    }
    let mut q = Quadrotor::new(EpisodeMode::Eval);
    q.set_state(&[0.0, 0.0, 1.0, 0.0, 1.4, 0.0]).unwrap();
    assert!(!q.step(&[0.0, 0.0]).terminated);
}

#[test]
fn resets_training_random_evaluation_fixed() {
    let mut q = Quadrotor::new(EpisodeMode::Train);
    let mut seen = Vec::new();
    for seed in 0..200 {
        q.reset(seed);
        let s = q.state();
        let bounds = [
            (-1.5, 1.5),
            (-1.0, 1.0),
            (0.5, 1.5),
            (-1.0, 1.0),
            (-0.2, 0.2),
            (-0.1, 0.1),
        ];
        for (v, (lo, hi)) in s.iter().zip(bounds) {
            assert!(*v >= lo && *v <= hi, "seed {seed}: {s:?}");
        }
        seen.push(s);
    }
    q.reset(7);
    assert_eq!(q.state(), seen[7]);
    assert_ne!(seen[7], seen[8]);
    let mut e = Quadrotor::new(EpisodeMode::Eval);
    e.reset(3);
    assert_eq!(e.state(), EVAL_START.to_vec());
}

#[test]
fn differential_thrust_pitches() {
    // θ̈ = L (T2 − T1) / (I √2): more thrust on motor 2 pitches positive, and x accelerates with sin θ.
    let mut q = Quadrotor::new(EpisodeMode::Eval);
    q.reset(0);
    for _ in 0..5 {
        q.step(&[-0.1, 0.1]);
    }
    let s = q.state();
    assert!(s[4] > 0.0 && s[5] > 0.0 && s[1] > 0.0, "{s:?}");
}
