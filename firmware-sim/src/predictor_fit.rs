//! The least-squares fit of the `predict` answer's one-step predictor `ŝ' = A·ŝ + B·φ(a) + c`
//! (`shield_core::Predictor`: `φ(a) = a`, or hat functions of each action component on `knots`
//! knots), in observation coordinates, from the transitions of plant episodes: f64 normal
//! equations, solved by Cholesky, stored as f32.
//!
//! The normal equations are sums (the Gram matrix of `z = [s, φ(a), 1]` and its products with
//! `s'`), so the result depends only on the transitions and their order: deterministic for a
//! given derivation. The transitions are kept too: the prediction's errors on them (computed
//! with shield-core's f32 arithmetic, as on the device) give its tolerance and its quality.

use anyhow::{bail, Result};
use bundle_build::OwnedPredictor;
use shield_core::{hat, predictor_inputs, Predictor};

/// The sums of a linear least-squares fit of `s'` on `[s, φ(a), 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearFit {
    n: usize,
    m: usize,
    knots: u8,
    /// The action bounds (the input map's range).
    act_low: Vec<f32>,
    act_high: Vec<f32>,
    /// Inputs of `φ(a)`.
    inputs: usize,
    /// `Σ z·zᵀ`, `(n+m+1)²`, row-major.
    gram: Vec<f64>,
    /// `Σ z·s'ᵀ`, `(n+m+1) × n`, row-major.
    cross: Vec<f64>,
    /// The transitions, `n + m + n` values each (`s`, `a`, `s'`).
    transitions: Vec<f32>,
    pairs: u64,
}

/// A solved fit: the coefficients and how well they predict the transitions they came from.
#[derive(Clone, Debug, PartialEq)]
pub struct FitResult {
    /// The predictor: `A` (`n × n`), `B` (`n × inputs`), both row-major, `c` (`n`), then the
    /// tolerance (`n`): `shield_core`'s order. The tolerance is 0 here (nothing checked); the
    /// caller sets it from [`FitResult::max_error`] ([`FitResult::with_tolerance`]).
    pub predictor: OwnedPredictor,
    /// Per component, the largest one-step error of the prediction over its transitions.
    pub max_error: Vec<f32>,
    /// Per component, the RMS one-step error of the fit over its transitions.
    pub rms: Vec<f64>,
    /// Per component, the RMS one-step error of holding the frame (`ŝ' = s`), for comparison.
    pub rms_hold: Vec<f64>,
    /// Transitions fitted.
    pub pairs: u64,
}

/// Ridge on each diagonal entry, relative to it: makes the normal equations solvable when a
/// component never moved (collinear with the constant) without moving a fitted coefficient.
const RIDGE: f64 = 1e-9;

impl LinearFit {
    /// An empty fit for `n` observation components and the action bounds `act` (`m`
    /// components), with `knots` knots of the input map (0: linear in the action).
    pub fn new(n: usize, act: (&[f32], &[f32]), knots: u8) -> LinearFit {
        let m = act.0.len();
        let inputs = predictor_inputs(m, knots);
        let p = n + inputs + 1;
        LinearFit {
            n,
            m,
            knots,
            act_low: act.0.to_vec(),
            act_high: act.1.to_vec(),
            inputs,
            gram: vec![0.0; p * p],
            cross: vec![0.0; p * n],
            transitions: Vec::new(),
            pairs: 0,
        }
    }

    /// Transitions added so far.
    pub fn pairs(&self) -> u64 {
        self.pairs
    }

    /// Add the transition `s --a--> next` (each of its dimension, else ignored).
    pub fn add(&mut self, s: &[f32], a: &[f32], next: &[f32]) {
        if s.len() != self.n || a.len() != self.m || next.len() != self.n {
            return;
        }
        let z: Vec<f64> = s
            .iter()
            .map(|v| f64::from(*v))
            .chain(self.features(a))
            .chain([1.0])
            .collect();
        let p = z.len();
        for (i, zi) in z.iter().enumerate() {
            for (j, zj) in z.iter().enumerate() {
                self.gram[i * p + j] += zi * zj;
            }
            for (k, y) in next.iter().enumerate() {
                self.cross[i * self.n + k] += zi * f64::from(*y);
            }
        }
        self.transitions.extend(s.iter().chain(a).chain(next));
        self.pairs += 1;
    }

    /// `φ(a)`: the action, or per component its hat functions (`shield_core::hat`, the same f32
    /// arithmetic as the device).
    fn features(&self, a: &[f32]) -> Vec<f64> {
        if self.knots == 0 {
            return a.iter().map(|v| f64::from(*v)).collect();
        }
        let k = usize::from(self.knots);
        let mut phi = vec![0.0f64; self.inputs];
        for (j, u) in a.iter().enumerate() {
            let (at, f) = hat(*u, self.act_low[j], self.act_high[j], self.knots);
            phi[j * k + at] = f64::from(1.0 - f);
            phi[j * k + at + 1] = f64::from(f);
        }
        phi
    }

    /// Solve the normal equations.
    ///
    /// # Errors
    /// No transition, or transitions that do not determine the predictor (a Gram matrix that is
    /// not positive definite even with the ridge; e.g. non-finite frames).
    pub fn solve(&self) -> Result<FitResult> {
        let (n, m) = (self.n, self.inputs);
        let p = n + m + 1;
        if self.pairs == 0 {
            bail!("no transition to fit the predictor on");
        }
        let mut g = self.gram.clone();
        for i in 0..p {
            let d = g[i * p + i];
            // A feature that was always 0 gets coefficient 0.
            g[i * p + i] = if d > 0.0 { d * (1.0 + RIDGE) } else { 1.0 };
        }
        let l = cholesky(&g, p)?;
        // W (p × n): G·W = cross, column by column.
        let mut w = vec![0.0f64; p * n];
        for k in 0..n {
            let rhs: Vec<f64> = (0..p).map(|i| self.cross[i * n + k]).collect();
            let col = cholesky_solve(&l, p, &rhs);
            for i in 0..p {
                w[i * n + k] = col[i];
            }
        }
        let mut coefficients = Vec::with_capacity(n * p);
        for i in 0..n {
            coefficients.extend((0..n).map(|j| w[j * n + i] as f32));
        }
        for i in 0..n {
            coefficients.extend((0..m).map(|j| w[(n + j) * n + i] as f32));
        }
        coefficients.extend((0..n).map(|i| w[(n + m) * n + i] as f32));
        if coefficients.iter().any(|c| !c.is_finite()) {
            bail!("the predictor's fit is not finite (the transitions do not determine it)");
        }
        coefficients.extend(std::iter::repeat_n(0.0, n));
        let (max_error, rms, rms_hold) = self.errors(&coefficients);
        Ok(FitResult {
            predictor: OwnedPredictor {
                knots: self.knots,
                coefficients,
            },
            max_error,
            rms,
            rms_hold,
            pairs: self.pairs,
        })
    }

    /// Per component over the transitions: the largest error of the prediction, its RMS, and
    /// the RMS error of holding the frame; the prediction is shield-core's (f32, as on the device).
    fn errors(&self, coefficients: &[f32]) -> (Vec<f32>, Vec<f64>, Vec<f64>) {
        let (n, m) = (self.n, self.m);
        let model: Vec<u8> = coefficients.iter().flat_map(|c| c.to_le_bytes()).collect();
        let p = Predictor {
            knots: self.knots,
            model: &model,
        };
        let mut max = vec![0.0f32; n];
        let (mut sq, mut sq_hold) = (vec![0.0f64; n], vec![0.0f64; n]);
        for t in self.transitions.chunks_exact(2 * n + m) {
            let (s, rest) = t.split_at(n);
            let (a, next) = rest.split_at(m);
            for i in 0..n {
                let e = (p.component(i, s, a, &self.act_low, &self.act_high) - next[i]).abs();
                max[i] = max[i].max(e);
                sq[i] += f64::from(e) * f64::from(e);
                sq_hold[i] += f64::from(next[i] - s[i]).powi(2);
            }
        }
        let count = self.pairs.max(1) as f64;
        let rms = |v: Vec<f64>| v.into_iter().map(|x| (x / count).sqrt()).collect();
        (max, rms(sq), rms(sq_hold))
    }
}

impl FitResult {
    /// The predictor with its tolerance per component: `factor ·` [`FitResult::max_error`]
    /// `+ floor[i]` (the tolerance is how far a trusted frame may be from the prediction).
    pub fn with_tolerance(&self, factor: f32, floor: &[f32]) -> OwnedPredictor {
        let mut p = self.predictor.clone();
        let n = self.max_error.len();
        let at = p.coefficients.len() - n;
        for (i, (t, e)) in p.coefficients[at..]
            .iter_mut()
            .zip(&self.max_error)
            .enumerate()
        {
            *t = factor * e + floor.get(i).copied().unwrap_or(0.0);
        }
        p
    }
}

/// The fit's quality as Markdown, one row per component named by the task: the RMS one-step
/// error of the prediction and of holding the frame, over the transitions fitted.
pub fn markdown(f: &FitResult, names: &[String]) -> String {
    let mut s = format!(
        "one-step predictor ({} knots), least squares over {} transitions:\n\n| component | RMS error, predicted | largest error, predicted | RMS error, frame held |\n|---|---:|---:|---:|\n",
        f.predictor.knots, f.pairs
    );
    for (j, ((e, m), h)) in f.rms.iter().zip(&f.max_error).zip(&f.rms_hold).enumerate() {
        let name = names.get(j).map_or("?", |n| n.as_str());
        s.push_str(&format!("| {j} {name} | {e:.3e} | {m:.3e} | {h:.3e} |\n"));
    }
    s
}

/// The lower Cholesky factor of the symmetric `p × p` matrix `g` (row-major).
fn cholesky(g: &[f64], p: usize) -> Result<Vec<f64>> {
    let mut l = vec![0.0f64; p * p];
    for i in 0..p {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * p + k] * l[j * p + k]).sum();
            let v = g[i * p + j] - s;
            if i == j {
                if !(v > 0.0 && v.is_finite()) {
                    bail!("the transitions do not determine the predictor (feature {i} depends on the others)");
                }
                l[i * p + i] = v.sqrt();
            } else {
                l[i * p + j] = v / l[j * p + j];
            }
        }
    }
    Ok(l)
}

/// `x` with `L·Lᵀ·x = b`.
fn cholesky_solve(l: &[f64], p: usize, b: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0f64; p];
    for i in 0..p {
        let s: f64 = (0..i).map(|k| l[i * p + k] * y[k]).sum();
        y[i] = (b[i] - s) / l[i * p + i];
    }
    let mut x = vec![0.0f64; p];
    for i in (0..p).rev() {
        let s: f64 = (i + 1..p).map(|k| l[k * p + i] * x[k]).sum();
        x[i] = (y[i] - s) / l[i * p + i];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream in [-1, 1) (SplitMix64's upper bits).
    fn stream(seed: u64) -> impl FnMut() -> f32 {
        let mut x = seed;
        move || {
            x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        }
    }

    #[test]
    fn the_fit_recovers_a_known_linear_plant() {
        // ŝ' = A s + B a + c with 3 components and 2 actions.
        let a_m = [[0.9f32, 0.1, 0.0], [-0.2, 1.0, 0.05], [0.0, 0.3, 0.7]];
        let b_m = [[0.0f32, 0.5], [1.0, 0.0], [0.25, -0.25]];
        let c = [0.01f32, -0.02, 0.3];
        let mut r = stream(7);
        let mut fit = LinearFit::new(3, (&[-1.0; 2], &[1.0; 2]), 0);
        for _ in 0..500 {
            let s = [r(), r(), r()];
            let a = [r(), r()];
            let next: Vec<f32> = (0..3)
                .map(|i| {
                    let f64_sum = f64::from(c[i])
                        + (0..3)
                            .map(|j| f64::from(a_m[i][j]) * f64::from(s[j]))
                            .sum::<f64>()
                        + (0..2)
                            .map(|j| f64::from(b_m[i][j]) * f64::from(a[j]))
                            .sum::<f64>();
                    f64_sum as f32
                })
                .collect();
            fit.add(&s, &a, &next);
        }
        let got = fit.solve().unwrap();
        let coefficients = &got.predictor.coefficients[..18];
        let want: Vec<f32> = a_m
            .iter()
            .flatten()
            .chain(b_m.iter().flatten())
            .chain(&c)
            .copied()
            .collect();
        assert_eq!(coefficients.len(), want.len());
        for (k, (g, w)) in coefficients.iter().zip(&want).enumerate() {
            assert!((g - w).abs() < 1e-5, "coefficient {k}: {g} vs {w}");
        }
        assert!(got.rms.iter().all(|e| *e < 1e-6), "{:?}", got.rms);
        assert!(
            got.max_error.iter().all(|e| *e < 1e-5),
            "{:?}",
            got.max_error
        );
        // The tolerance slots: 0 until set, then factor · max error + floor.
        assert_eq!(&got.predictor.coefficients[18..], &[0.0; 3]);
        let t = got.with_tolerance(2.0, &[1.0, 2.0, 3.0]);
        assert_eq!(t.coefficients[18], 2.0 * got.max_error[0] + 1.0);
        assert_eq!(t.coefficients[20], 2.0 * got.max_error[2] + 3.0);
        assert!(got.rms_hold.iter().all(|e| *e > 0.1), "{:?}", got.rms_hold);
        assert_eq!(got.pairs, 500);
    }

    #[test]
    fn a_component_that_never_moved_is_fitted_and_nothing_is_refused_silently() {
        // The second component is always 2: collinear with the constant; the ridge resolves it
        // and the prediction of it stays 2.
        let mut r = stream(3);
        let mut fit = LinearFit::new(2, (&[-1.0], &[1.0]), 0);
        for _ in 0..200 {
            let (s0, u) = (r(), r());
            fit.add(&[s0, 2.0], &[u], &[0.5 * s0 + u, 2.0]);
        }
        let f = fit.solve().unwrap();
        let co = &f.predictor.coefficients;
        let (a, b, c) = (&co[..4], &co[4..6], &co[6..8]);
        let predicted = |s0: f32, u: f32| {
            let s = [s0, 2.0];
            (0..2)
                .map(|i| c[i] + a[2 * i] * s[0] + a[2 * i + 1] * s[1] + b[i] * u)
                .collect::<Vec<_>>()
        };
        let p = predicted(0.3, -0.4);
        assert!((p[0] - (0.15 - 0.4)).abs() < 1e-4, "{p:?}");
        assert!((p[1] - 2.0).abs() < 1e-4, "{p:?}");
        assert!(LinearFit::new(2, (&[-1.0], &[1.0]), 0).solve().is_err());
        // Wrong lengths are not added.
        fit.add(&[1.0], &[0.0], &[1.0, 2.0]);
        assert_eq!(fit.pairs(), 200);
    }
}
