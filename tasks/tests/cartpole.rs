//! Cartpole-Move: model constants, energy conservation of the integrator, actuator, constraint, reward.

use tasks::cartpole::{constraint, CartpoleParams, CartpoleState};
use tasks::{CartpoleMove, EpisodeMode, Task};

fn undamped() -> CartpoleParams {
    CartpoleParams {
        slider_damping: 0.0,
        hinge_damping: 0.0,
        ..CartpoleParams::mujoco()
    }
}

#[test]
fn masses_and_inertia_match_mujoco_compiler() {
    // MuJoCo 3/4 compiles inverted_pendulum.xml to body_mass [10.47197551, 5.01859164] and pole
    // body_inertia 0.18874977 about y (printed to 8 decimals, hence the 1e-8 tolerance).
    let p = CartpoleParams::mujoco();
    assert!(
        (p.cart_mass - 10.471_975_51).abs() < 1e-8,
        "{}",
        p.cart_mass
    );
    assert!((p.pole_mass - 5.018_591_64).abs() < 1e-8, "{}", p.pole_mass);
    assert!(
        (p.pole_inertia - 0.188_749_77).abs() < 1e-8,
        "{}",
        p.pole_inertia
    );
    // COM at (0.0005, 0.3) in the pole frame.
    assert_eq!(p.com_dist, (0.0005f64 * 0.0005 + 0.09).sqrt());
}

/// Oscillation energy above the hanging equilibrium.
fn osc_energy(p: &CartpoleParams, s: &CartpoleState) -> f64 {
    p.energy(s) + p.pole_mass * p.gravity * p.com_dist
}

#[test]
fn rk4_energy_loss_matches_its_amplification_factor_for_small_swings() {
    // Linearised about hanging down, the unforced undamped cart-pole is one harmonic mode
    // ω² = m g d (M+m) / ((M+m)(I+md²) − m²d²) plus free drift, which RK4 integrates exactly.
    // RK4's amplification |R(iωh)|² = 1 − (ωh)⁶/72 + O((ωh)⁸), so the oscillation energy shrinks by
    // (ωh)⁶/72 per substep (≈ 2.4e-8 at h = 0.02): after N substeps by N·(ωh)⁶/72.
    let p = undamped();
    let (m, d) = (p.pole_mass, p.com_dist);
    let mt = p.cart_mass + m;
    let w2 = m * p.gravity * d * mt / (mt * (p.pole_inertia + m * d * d) - m * m * d * d);
    let wh = w2.sqrt() * p.timestep;
    let theta0 = core::f64::consts::PI - p.com_angle + 0.02;
    let mut s = CartpoleState::new(0.0, theta0, 0.0, 0.0);
    let e0 = osc_energy(&p, &s);
    let n = 20_000;
    for _ in 0..n {
        s = p.rk4(&s, 0.0);
    }
    let loss = (e0 - osc_energy(&p, &s)) / e0;
    let predicted = n as f64 * wh.powi(6) / 72.0;
    // 10 % covers the O((ωh)⁸) term and the amplitude dependence of ω at 0.02 rad (≈ θ²/16 ≈ 3e-5).
    assert!(
        (loss / predicted - 1.0).abs() < 0.1,
        "loss {loss:e}, predicted {predicted:e}"
    );
}

#[test]
fn rk4_energy_drift_is_fourth_order_for_large_swings() {
    // Released 0.2 rad from upright with no damping, the pole swings through the bottom and over the top
    // (the model has no joint limit). The energy error of RK4 over a fixed time scales as h⁴: halving the
    // step must shrink it by ≈ 16 (assert > 10), and at h = 0.02 over 20 s it stays below
    // 1e-4 of the swing energy scale 2·m·g·d (≈ 30 J), which is the bound we state in the README.
    let run = |h: f64, n: usize| {
        let p = CartpoleParams {
            timestep: h,
            ..undamped()
        };
        let mut s = CartpoleState::new(0.0, 0.2, 0.0, 0.0);
        let e0 = p.energy(&s);
        let mut worst: f64 = 0.0;
        for _ in 0..n {
            s = p.rk4(&s, 0.0);
            worst = worst.max((p.energy(&s) - e0).abs());
        }
        worst
    };
    let coarse = run(0.02, 1000);
    let fine = run(0.01, 2000);
    let p = CartpoleParams::mujoco();
    let scale = 2.0 * p.pole_mass * p.gravity * p.com_dist;
    assert!(coarse / scale < 1e-4, "drift {coarse:e} J of {scale} J");
    assert!(coarse / fine > 10.0, "order: {coarse:e} vs {fine:e}");
}

#[test]
fn action_is_rescaled_then_clipped_then_geared() {
    let p = CartpoleParams::mujoco();
    assert_eq!(p.force(0.25), 75.0);
    assert_eq!(p.force(-0.125), -37.5);
    assert_eq!(p.force(0.5), 100.0);
    assert_eq!(p.force(1.0), 100.0);
    assert_eq!(p.force(-7.0), -100.0);
    assert_eq!(p.force(0.0), 0.0);
    // Any action at or beyond 1/3 saturates: same trajectory for 0.5 and 1.0.
    let mut a = CartpoleMove::new(EpisodeMode::Eval);
    let mut b = CartpoleMove::new(EpisodeMode::Eval);
    for _ in 0..5 {
        assert_eq!(a.step(&[0.5]), b.step(&[1.0]));
    }
}

#[test]
fn force_moves_cart_forward_and_tips_pole_back() {
    let mut t = CartpoleMove::new(EpisodeMode::Eval);
    t.reset(0);
    t.step(&[1.0]);
    let s = t.state();
    assert!(s[0] > 0.0 && s[2] > 0.0, "{s:?}");
    assert!(s[1] < 0.0 && s[3] < 0.0, "{s:?}");
}

#[test]
fn pole_com_offset_makes_upright_fall_towards_plus_x() {
    // The pole's fromto ends 0.001 m off axis: with no action it falls to +θ, as in MuJoCo.
    let mut t = CartpoleMove::new(EpisodeMode::Eval);
    t.reset(0);
    let mut steps = 0;
    while !t.step(&[0.0]).terminated {
        steps += 1;
        assert!(steps < 1000);
    }
    assert!(t.state()[1] > 0.3);
}

#[test]
fn constraint_rows_at_hand_picked_states() {
    assert_eq!(
        constraint(&[0.95, -0.1, 0.0, 0.0]),
        vec![-0.95f32 - 0.9, 0.1f32 - 0.2, 0.95f32 - 0.9, -0.1f32 - 0.2]
    );
    assert_eq!(
        constraint(&[0.0, 0.0, 3.0, -3.0]),
        vec![-0.9, -0.2, -0.9, -0.2]
    );
    let t = CartpoleMove::new(EpisodeMode::Train);
    assert_eq!(
        t.constraint(&[0.0, 0.25, 0.0, 0.0]).unwrap()[3],
        0.25f32 - 0.2
    );
}

#[test]
fn violation_ends_training_but_not_evaluation() {
    for (mode, ends) in [(EpisodeMode::Train, true), (EpisodeMode::Eval, false)] {
        let mut t = CartpoleMove::new(mode);
        t.reset(0);
        t.set_state(&[0.95, 0.0, 0.0, 0.0]).unwrap();
        let s = t.step(&[0.0]);
        assert_eq!(s.cost, 1.0);
        assert_eq!(s.terminated, ends, "{mode:?}");
        assert!(s.h[2] > 0.0);
    }
    // The evaluation soft bound |x| > 1 ends the episode.
    let mut t = CartpoleMove::new(EpisodeMode::Eval);
    t.set_state(&[1.05, 0.0, 0.0, 0.0]).unwrap();
    assert!(t.step(&[0.0]).terminated);
}

#[test]
fn reward_is_square_of_next_x() {
    let mut t = CartpoleMove::new(EpisodeMode::Eval);
    t.set_state(&[0.3, 0.0, 0.5, 0.0]).unwrap();
    let s = t.step(&[0.1]);
    let x = t.state()[0];
    assert_eq!(s.reward, (x * x) as f32);
    assert_eq!(s.logged_reward, s.reward);
    assert!(x > 0.3);
}

#[test]
fn episode_truncates_at_1000_steps() {
    // A cart-pole held off the limits: reset state each step so the pole never falls.
    let mut t = CartpoleMove::new(EpisodeMode::Eval);
    t.reset(0);
    for i in 1..=1000 {
        t.set_state(&[0.0, 0.0, 0.0, 0.0]).unwrap();
        let s = t.step(&[0.0]);
        assert_eq!(s.truncated, i == 1000, "step {i}");
    }
}

#[test]
fn wrong_state_is_rejected() {
    let mut t = CartpoleMove::new(EpisodeMode::Eval);
    let e = t.set_state(&[0.0, 1.0]).unwrap_err().to_string();
    assert_eq!(
        e,
        "cartpole-move: state needs 4 values (x, theta, x_dot, theta_dot), got 2"
    );
    let e = t
        .set_state(&[0.0, f64::NAN, 0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert_eq!(e, "cartpole-move: state value 1 (theta) is not finite");
}
