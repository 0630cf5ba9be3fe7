//! Host and device compute the shared rules to the same bits (`shield_core::rules`): the soft
//! clamp of log σ (host `drc::soft_clamp`), the β-quantile combined over rows (host
//! `drc::z_beta_batch` against the device's `certificate::combine`), and the training switch (host
//! `agents::switch` against the device filter's `Mode::Train`). A seeded loop over random inputs
//! plus the edge cases (signed zeros, infinities, NaN, the clamp bounds and their neighbours, the
//! threshold and its neighbours).

#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

use firmware_sim::synthetic::{bundle, constant_certificate, Synthetic};
use host_trainer::agents::switch;
use host_trainer::drc::{soft_clamp, z_beta_batch, DrcCache};
use host_trainer::nn::Matrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::{certificate, Bundle, Header, Mode, MAX_ROWS};
use tasks::TaskId;

/// `x` and its two f32 neighbours.
fn around(x: f32) -> [f32; 3] {
    [x.next_down(), x, x.next_up()]
}

/// Edge values for a soft clamp into `[min, max]`.
fn edges(min: f32, max: f32) -> Vec<f32> {
    let mut v = vec![
        0.0,
        -0.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MAX,
        f32::MIN,
        f32::MIN_POSITIVE,
        1e-40,
        -1e-40,
        1e30,
        -1e30,
    ];
    for x in [
        min,
        max,
        0.5 * (min + max),
        min - 20.0,
        max + 20.0,
        88.0,
        -88.0,
        -104.0,
    ] {
        v.extend(around(x));
    }
    v
}

/// A raw log σ: mostly around the clamp bounds, sometimes far outside, sometimes an edge value.
fn random_raw(rng: &mut ChaCha8Rng, min: f32, max: f32, edge: &[f32]) -> f32 {
    match rng.random_range(0..10) {
        0 => edge[rng.random_range(0..edge.len())],
        1 => rng.random_range(-1e4f32..1e4),
        _ => rng.random_range(min - 8.0..max + 8.0),
    }
}

/// Clamp bounds: the trainer's default, the synthetic bundles', and random ordered pairs.
fn bounds(rng: &mut ChaCha8Rng, i: usize) -> (f32, f32) {
    match i % 4 {
        0 => (-4.0, 4.0),
        1 => (-5.0, 2.0),
        _ => {
            let a = rng.random_range(-20.0f32..5.0);
            (a, a + rng.random_range(0.01f32..15.0))
        }
    }
}

fn same(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn soft_clamp_is_the_devices() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut checked = 0usize;
    for i in 0..400 {
        let (min, max) = bounds(&mut rng, i);
        let edge = edges(min, max);
        let raws = edge
            .iter()
            .copied()
            .chain((0..2000).map(|_| random_raw(&mut rng, min, max, &edge)));
        for raw in raws {
            let host = soft_clamp(raw, min, max).0;
            let device = certificate::soft_clamp(raw, min, max);
            assert!(
                same(host, device),
                "soft_clamp({raw:e}, {min}, {max}): host {host:e}, device {device:e}"
            );
            checked += 1;
        }
    }
    assert!(checked > 800_000);
}

/// A header for `combine`: a real bundle's, with the rows, Φ⁻¹(β) and clamp bounds replaced.
fn header(base: &Header, rows: usize, phi: f32, min: f32, max: f32) -> Header {
    let mut h = base.clone();
    h.rows = rows as u8;
    h.phi_inv_beta = phi;
    h.log_std_min = min;
    h.log_std_max = max;
    h
}

#[test]
fn z_beta_of_a_batch_is_the_devices_combine() {
    let bytes = bundle(&Synthetic::new(TaskId::CartpoleMove));
    let base = Bundle::parse(&bytes).unwrap().header().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut checked = 0usize;
    for i in 0..2000 {
        let (min, max) = bounds(&mut rng, i);
        let edge = edges(min, max);
        let rows = rng.random_range(1..=MAX_ROWS);
        let batch = rng.random_range(1..64);
        let phi = match i % 5 {
            0 => 0.0,
            1 => -0.0,
            2 => 1.644_853_6,
            _ => rng.random_range(-4.0f32..4.0),
        };
        let mu_edge = [0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 1e30];
        let mu: Vec<f32> = (0..batch * rows)
            .map(|_| match rng.random_range(0..20) {
                0 => mu_edge[rng.random_range(0..mu_edge.len())],
                // ties between rows
                1 => 1.0,
                _ => rng.random_range(-10.0f32..10.0),
            })
            .collect();
        let raw: Vec<f32> = (0..batch * rows)
            .map(|_| match rng.random_range(0..20) {
                0 => 0.5 * (min + max), // ties between rows
                _ => random_raw(&mut rng, min, max, &edge),
            })
            .collect();
        // The host: the clamp as `Drc::forward` applies it, then the batch Z_β.
        let mut cache = DrcCache::default();
        cache.mu = Matrix::from_vec(batch, rows, mu.clone());
        let clamped = raw.iter().map(|&r| soft_clamp(r, min, max).0).collect();
        cache.log_std = Matrix::from_vec(batch, rows, clamped);
        let (mut d_mu, mut d_ls) = (Matrix::default(), Matrix::default());
        let host = z_beta_batch(&cache, phi, None, &mut d_mu, &mut d_ls);
        let h = header(&base, rows, phi, min, max);
        for (b, zh) in host.iter().enumerate() {
            let r = b * rows..(b + 1) * rows;
            let zd = certificate::combine(&h, &mu[r.clone()], &raw[r]);
            assert!(
                same(*zh, zd),
                "row block {b}: host {zh:e}, device {zd:e} (μ {:?}, raw log σ {:?})",
                cache.mu.row(b),
                &raw[b * rows..(b + 1) * rows]
            );
            checked += 1;
        }
    }
    assert!(checked > 50_000);
}

/// Host switch mask for one row, against the device's Train decision on the same certificate.
fn host_intervenes(z: f32, threshold: f32) -> bool {
    let a = Matrix::from_vec(1, 1, vec![0.25]);
    let s = Matrix::from_vec(1, 1, vec![-0.75]);
    let (out, mask) = switch(&a, &[z], threshold, &s);
    assert_eq!(out.get(0, 0), if mask[0] { -0.75 } else { 0.25 });
    mask[0]
}

#[test]
fn switch_is_the_devices_train_mode() {
    // Rule level: every certificate against every threshold, edges included.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let special = [0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 1e-40];
    for _ in 0..20_000 {
        let thr = match rng.random_range(0..4) {
            0 => special[rng.random_range(0..special.len())],
            _ => rng.random_range(-5.0f32..5.0),
        };
        let mut zs: Vec<f32> = around(thr).to_vec();
        zs.extend(special);
        zs.push(rng.random_range(-10.0f32..10.0));
        for z in zs {
            assert_eq!(
                host_intervenes(z, thr),
                shield_core::rules::train_switch(z, 0.0, thr),
                "z {z:e}, threshold {thr:e}"
            );
        }
    }
    // Device level: the filter's Train decision on bundles whose certificate sits exactly at,
    // just under and just over the threshold (constant certificates), and on a mixed bundle.
    let task = TaskId::CartpoleMove;
    let gain = [0.0f32; 4];
    let mut checked = 0usize;
    for gap in [0.0f32, 1e-6, -1e-6, 0.5, -0.5] {
        let bytes = constant_certificate(task, gap, &gain);
        checked += device_agrees(&bytes, &mut rng, 200);
    }
    checked += device_agrees(&bundle(&Synthetic::new(task)), &mut rng, 2000);
    assert!(checked >= 3000);
}

/// Random in-bounds proposals through the device filter (Train); the host switch on the device's
/// certificate and threshold must make the same choice. Returns the states checked.
fn device_agrees(bytes: &[u8], rng: &mut ChaCha8Rng, n: usize) -> usize {
    let b = Bundle::parse(bytes).unwrap();
    let h = b.header();
    assert_eq!(h.margin, 0.0, "the trainer's bundles have margin 0");
    for _ in 0..n {
        let obs: Vec<f32> = (0..h.obs_dim)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        let a: Vec<f32> = h
            .act_low
            .iter()
            .zip(h.act_high.iter())
            .map(|(&lo, &hi)| rng.random_range(lo..hi))
            .collect();
        let d = b.filter(&obs, &a, Mode::Train).unwrap();
        assert_eq!(
            host_intervenes(d.z_beta, h.train_threshold),
            d.intervened,
            "z {:e}, threshold {:e}",
            d.z_beta,
            h.train_threshold
        );
    }
    n
}
