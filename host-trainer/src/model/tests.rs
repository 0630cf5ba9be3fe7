//! Ensemble behaviour: fitting a known linear-Gaussian system, elite selection, determinism.

use super::*;
use crate::nn::{Matrix, Pool};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// True system: s' = A s + B a + ε_s, r = s₀ − 0.5·a + ε_r; targets [Δs₀, Δs₁, r].
const NOISE: [f32; 3] = [0.05, 0.1, 0.2];

fn true_mean(x: &[f32]) -> [f32; 3] {
    let (s0, s1, a) = (x[0], x[1], x[2]);
    let n0 = 0.9 * s0 + 0.1 * s1 + 0.5 * a;
    let n1 = -0.2 * s0 + 0.8 * s1 - 0.3 * a;
    [n0 - s0, n1 - s1, s0 - 0.5 * a]
}

fn dataset(n: usize, rng: &mut ChaCha8Rng) -> (Matrix, Matrix) {
    let mut x = Matrix::zeros(n, 3);
    let mut y = Matrix::zeros(n, 3);
    for r in 0..n {
        for c in 0..3 {
            x.set(r, c, rng.random_range(-1.0..1.0));
        }
        let m = true_mean(x.row(r));
        for c in 0..3 {
            y.set(r, c, m[c] + NOISE[c] * crate::nn::standard_normal(rng));
        }
    }
    (x, y)
}

fn small_config() -> EnsembleConfig {
    EnsembleConfig {
        members: 3,
        elites: 2,
        hidden: 64,
        batch_size: 128,
        ..EnsembleConfig::default()
    }
}

#[test]
fn fits_a_linear_gaussian_system() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (x, y) = dataset(4000, &mut rng);
    let mut model = Ensemble::new(small_config(), 3, 3, &mut rng);
    let pool = Pool::new(2);
    let report = model.fit(&x, &y, 3000, &mut rng, &pool);
    assert_eq!(report.holdout_rows, 800);
    let (tx, _) = dataset(1000, &mut rng);
    let mut pred = Prediction::default();
    model.predict(&tx, &mut rng, &mut pred);
    for (j, &noise) in NOISE.iter().enumerate() {
        let mut se = 0.0f64;
        let mut sd = 0.0f64;
        for r in 0..tx.rows() {
            se += f64::from(pred.mean.get(r, j) - true_mean(tx.row(r))[j]).powi(2);
            sd += f64::from(pred.std.get(r, j));
        }
        let rmse = (se / tx.rows() as f64).sqrt() as f32;
        let mean_sd = (sd / tx.rows() as f64) as f32;
        eprintln!(
            "dim {j}: mean RMSE {rmse:.4} (noise {}), predicted std {mean_sd:.4}",
            NOISE[j]
        );
        // The learned mean is well inside the noise band ...
        assert!(
            rmse < 0.3 * NOISE[j],
            "dim {j}: mean RMSE {rmse} vs noise {}",
            NOISE[j]
        );
        // ... and the predicted std tracks the true noise within a factor 1.1.
        assert!(
            mean_sd > noise / 1.1 && mean_sd < noise * 1.1,
            "dim {j}: predicted std {mean_sd} vs true {noise}"
        );
    }
    // Samples scatter around the mean with the predicted spread.
    let z: f64 = (0..tx.rows())
        .map(|r| {
            f64::from((pred.sample.get(r, 1) - pred.mean.get(r, 1)) / pred.std.get(r, 1)).powi(2)
        })
        .sum::<f64>()
        / tx.rows() as f64;
    assert!((z - 1.0).abs() < 0.15, "standardised sample variance {z}");
    // Every row was predicted by an elite.
    assert!(pred.member.iter().all(|m| model.elites().contains(m)));
}

#[test]
fn elites_are_the_lowest_holdout_losses() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let cfg = EnsembleConfig {
        members: 5,
        elites: 3,
        hidden: 8,
        ..EnsembleConfig::default()
    };
    let mut model = Ensemble::new(cfg, 3, 3, &mut rng);
    model.set_elites_from_losses(&[0.5, 0.1, f32::NAN, 0.3, 0.1]);
    assert_eq!(model.elites(), &[1, 4, 3]);
    // After a real fit the report's elites are the argsort of its holdout losses.
    let (x, y) = dataset(300, &mut rng);
    let report = model.fit(&x, &y, 20, &mut rng, &Pool::new(1));
    let mut order: Vec<usize> = (0..5).collect();
    order.sort_by(|&a, &b| report.holdout_mse[a].total_cmp(&report.holdout_mse[b]));
    assert_eq!(report.elites, order[..3]);
    assert_eq!(model.elites(), &order[..3]);
    assert!(report.holdout_mse.iter().all(|l| l.is_finite()));
}

#[test]
fn same_seed_gives_bit_identical_parameters_on_any_thread_count() {
    let run = |threads: usize| {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (x, y) = dataset(500, &mut rng);
        let mut model = Ensemble::new(small_config(), 3, 3, &mut rng);
        model.fit(&x, &y, 30, &mut rng, &Pool::new(threads));
        let mut pred = Prediction::default();
        model.predict(&x, &mut rng, &mut pred);
        (serde_json::to_string(&model).unwrap(), pred)
    };
    // fit_with_progress reports every step and gives the same model as fit.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (x, y) = dataset(500, &mut rng);
    let mut model = Ensemble::new(small_config(), 3, 3, &mut rng);
    let mut seen = Vec::new();
    model.fit_with_progress(&x, &y, 30, &mut rng, &Pool::new(2), &mut |s, n| {
        seen.push((s, n))
    });
    assert_eq!(seen, (1..=30).map(|s| (s, 30)).collect::<Vec<_>>());
    let mut pred = Prediction::default();
    model.predict(&x, &mut rng, &mut pred);
    let (a, pa) = run(1);
    assert_eq!(serde_json::to_string(&model).unwrap(), a);
    let (b, pb) = run(2);
    assert_eq!(a, b);
    assert_eq!(pa, pb);
    assert_ne!(a, run_other_seed());
}

fn run_other_seed() -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (x, y) = dataset(500, &mut rng);
    let mut model = Ensemble::new(small_config(), 3, 3, &mut rng);
    model.fit(&x, &y, 30, &mut rng, &Pool::new(1));
    serde_json::to_string(&model).unwrap()
}

#[test]
fn checkpoint_resume_continues_bit_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (x, y) = dataset(400, &mut rng);
    let mut model = Ensemble::new(small_config(), 3, 3, &mut rng);
    let pool = Pool::new(2);
    model.fit(&x, &y, 10, &mut rng, &pool);
    let mut resumed: Ensemble =
        serde_json::from_str(&serde_json::to_string(&model).unwrap()).unwrap();
    let mut rng2 = rng.clone();
    let r1 = model.fit(&x, &y, 10, &mut rng, &pool);
    let r2 = resumed.fit(&x, &y, 10, &mut rng2, &pool);
    assert_eq!(r1, r2);
    assert_eq!(
        serde_json::to_string(&model).unwrap(),
        serde_json::to_string(&resumed).unwrap()
    );
}

#[test]
#[should_panic(expected = "targets have 2 columns, the model predicts 3")]
fn wrong_target_width_is_a_clear_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut model = Ensemble::new(small_config(), 3, 3, &mut rng);
    model.fit(
        &Matrix::zeros(4, 3),
        &Matrix::zeros(4, 2),
        1,
        &mut rng,
        &Pool::new(1),
    );
}
