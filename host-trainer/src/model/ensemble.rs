//! The Gaussian dynamics-model ensemble of DRPO (MBPO-style), the authors' code (host-trainer/README-trainer.md) "Model".
//!
//! Each member is an MLP `[s, a] → 2 × 200 swish → [μ | raw log σ²]` over the target vector the caller
//! chooses (`[Δs, r]`, or `[Δs, r, h]` when the constraint is learned), with learned per-dimension
//! log-variance bounds (init −10 / 1) and the NLL of [`gaussian_nll`](super::gaussian_nll). Inputs and
//! targets are standardised with statistics of the training split. Every member has its own Adam
//! (lr 1e-3, weight decay 1e-4 as L2 on all its parameters, the bounds included, as
//! `torch.optim.Adam(model.parameters(), weight_decay=...)` does) and its own random mini-batches.
//! After a fit, the `elites` members with the lowest holdout MSE are kept for prediction, and each
//! predicted row comes from one elite drawn at random with the caller's RNG.

use super::nll::{bounded_log_var, gaussian_nll, LogVarBounds, NllParts};
use super::normalizer::Normalizer;
use crate::nn::{
    standard_normal, Activation, Adam, AdamConfig, Matrix, Mlp, MlpCache, MlpGrads, Pool,
};
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Ensemble hyper-parameters (defaults: the authors' code (host-trainer/README-trainer.md) and MBPO's code).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnsembleConfig {
    /// Members trained (7; the paper says 5, the code uses 7).
    pub members: usize,
    /// Members kept for prediction (5).
    pub elites: usize,
    /// Hidden width (200).
    pub hidden: usize,
    /// Hidden layers (2).
    pub layers: usize,
    /// Adam learning rate (1e-3).
    pub lr: f32,
    /// Adam L2 weight decay (1e-4).
    pub weight_decay: f32,
    /// Initial lower log-variance bound (−10).
    pub init_min_log_var: f32,
    /// Initial upper log-variance bound (1).
    pub init_max_log_var: f32,
    /// Weight of the bound penalty `Σ max − Σ min` (0.01).
    pub log_var_bound_weight: f32,
    /// Rows per member per training step (256).
    pub batch_size: usize,
    /// Fraction of the data held out for elite selection (0.2, as MBPO).
    pub holdout_fraction: f32,
    /// At most this many holdout rows (5000, as MBPO).
    pub max_holdout: usize,
}

impl Default for EnsembleConfig {
    fn default() -> Self {
        EnsembleConfig {
            members: 7,
            elites: 5,
            hidden: 200,
            layers: 2,
            lr: 1e-3,
            weight_decay: 1e-4,
            init_min_log_var: -10.0,
            init_max_log_var: 1.0,
            log_var_bound_weight: 0.01,
            batch_size: 256,
            holdout_fraction: 0.2,
            max_holdout: 5000,
        }
    }
}

/// One ensemble member: network, learned log-variance bounds, optimiser, and reusable buffers.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Member {
    /// `[s, a]` (normalised) → `[μ | raw log σ²]` (normalised target space).
    pub net: Mlp,
    /// Learned upper log-variance bound per target dimension.
    pub max_log_var: Vec<f32>,
    /// Learned lower log-variance bound per target dimension.
    pub min_log_var: Vec<f32>,
    adam: Adam,
    #[serde(skip)]
    work: Work,
}

/// Buffers reused across steps (not part of the state; rebuilt after deserialising).
#[derive(Clone, Debug, Default)]
struct Work {
    rows: Vec<usize>,
    x: Matrix,
    y: Matrix,
    cache: MlpCache,
    grads: Option<MlpGrads>,
    d_raw: Matrix,
    d_max: Vec<f32>,
    d_min: Vec<f32>,
}

/// What [`Ensemble::fit`] did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Gradient steps taken.
    pub steps: usize,
    /// Training rows and holdout rows.
    pub train_rows: usize,
    /// Holdout rows (0: elites were chosen on the training rows).
    pub holdout_rows: usize,
    /// Mean over members of the NLL term in the last step (normalised target space, MBPO form; NaN
    /// when `steps` is 0).
    pub last_nll: f32,
    /// Holdout MSE of each member's mean (normalised target space).
    pub holdout_mse: Vec<f32>,
    /// The elites chosen, best first.
    pub elites: Vec<usize>,
}

/// The result of [`Ensemble::predict`] for a batch of `[s, a]` rows, in raw target units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prediction {
    /// The elite that predicted each row.
    pub member: Vec<usize>,
    /// Predicted mean per row.
    pub mean: Matrix,
    /// Predicted standard deviation per row.
    pub std: Matrix,
    /// `mean + std · ε`, `ε ~ N(0, 1)` from the caller's RNG.
    pub sample: Matrix,
}

/// The ensemble. Serialisable for checkpoints (buffers excluded).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Ensemble {
    config: EnsembleConfig,
    input_dim: usize,
    output_dim: usize,
    members: Vec<Member>,
    input_norm: Normalizer,
    target_norm: Normalizer,
    elites: Vec<usize>,
    #[serde(skip)]
    scratch: Work,
}

impl Member {
    fn new<R: Rng + ?Sized>(
        cfg: &EnsembleConfig,
        input: usize,
        output: usize,
        rng: &mut R,
    ) -> Self {
        let mut sizes = vec![input];
        sizes.extend(std::iter::repeat_n(cfg.hidden, cfg.layers));
        sizes.push(2 * output);
        Member {
            net: Mlp::new(&sizes, Activation::Swish, Activation::Identity, rng),
            max_log_var: vec![cfg.init_max_log_var; output],
            min_log_var: vec![cfg.init_min_log_var; output],
            adam: Adam::new(AdamConfig::new(cfg.lr, cfg.weight_decay)),
            work: Work::default(),
        }
    }

    /// One Adam step on the rows in `self.work.rows`.
    fn train_step(&mut self, data: &Data<'_>, bound_weight: f32) -> NllParts {
        let out_dim = self.max_log_var.len();
        let w = &mut self.work;
        w.x.gather_rows(data.inputs, &w.rows);
        data.input_norm.normalize(&mut w.x);
        w.y.gather_rows(data.targets, &w.rows);
        data.target_norm.normalize(&mut w.y);
        let grads = w.grads.get_or_insert_with(|| self.net.zero_grads());
        grads.zero();
        w.d_max.clear();
        w.d_max.resize(out_dim, 0.0);
        w.d_min.clear();
        w.d_min.resize(out_dim, 0.0);
        let raw = self.net.forward(&w.x, &mut w.cache);
        let parts = gaussian_nll(
            raw,
            &w.y,
            LogVarBounds {
                max: &self.max_log_var,
                min: &self.min_log_var,
                weight: bound_weight,
            },
            &mut w.d_raw,
            (&mut w.d_max, &mut w.d_min),
        );
        self.net.backward_params(&mut w.cache, &w.d_raw, grads);
        let mut g = grads.tensors();
        g.push(&w.d_max);
        g.push(&w.d_min);
        let mut p = self.net.params_mut();
        p.push(&mut self.max_log_var);
        p.push(&mut self.min_log_var);
        self.adam.step(&mut p, &g);
        parts
    }

    /// MSE of the predicted mean on the given rows, in normalised target space.
    fn mse(&mut self, data: &Data<'_>, rows: &[usize]) -> f32 {
        let d = self.max_log_var.len();
        let w = &mut self.work;
        w.x.gather_rows(data.inputs, rows);
        data.input_norm.normalize(&mut w.x);
        w.y.gather_rows(data.targets, rows);
        data.target_norm.normalize(&mut w.y);
        let raw = self.net.forward(&w.x, &mut w.cache);
        let mut sum = 0.0f64;
        for r in 0..rows.len() {
            for (j, &y) in w.y.row(r).iter().enumerate() {
                sum += f64::from(raw.get(r, j) - y).powi(2);
            }
        }
        (sum / (rows.len() * d).max(1) as f64) as f32
    }
}

/// The borrowed training data and the normalisers, shared read-only by the member jobs.
struct Data<'a> {
    inputs: &'a Matrix,
    targets: &'a Matrix,
    input_norm: &'a Normalizer,
    target_norm: &'a Normalizer,
}

impl Ensemble {
    /// A fresh ensemble for `input_dim` inputs (`obs + act`) and `output_dim` targets; members are
    /// initialised from `rng` one after the other.
    ///
    /// # Panics
    /// If `elites` is 0 or exceeds `members`.
    pub fn new<R: Rng + ?Sized>(
        config: EnsembleConfig,
        input_dim: usize,
        output_dim: usize,
        rng: &mut R,
    ) -> Self {
        assert!(
            config.elites >= 1 && config.elites <= config.members,
            "Ensemble: elites ({}) must be in 1..=members ({})",
            config.elites,
            config.members
        );
        let members = (0..config.members)
            .map(|_| Member::new(&config, input_dim, output_dim, rng))
            .collect();
        Ensemble {
            elites: (0..config.elites).collect(),
            input_norm: Normalizer::identity(input_dim),
            target_norm: Normalizer::identity(output_dim),
            config,
            input_dim,
            output_dim,
            members,
            scratch: Work::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EnsembleConfig {
        &self.config
    }

    /// The members (read-only).
    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The current elites, best first.
    pub fn elites(&self) -> &[usize] {
        &self.elites
    }

    /// Input and target normalisers in use.
    pub fn normalizers(&self) -> (&Normalizer, &Normalizer) {
        (&self.input_norm, &self.target_norm)
    }

    fn check_data(&self, inputs: &Matrix, targets: &Matrix) {
        assert_eq!(
            inputs.cols(),
            self.input_dim,
            "Ensemble: inputs have {} columns, the model takes {}",
            inputs.cols(),
            self.input_dim
        );
        assert_eq!(
            targets.cols(),
            self.output_dim,
            "Ensemble: targets have {} columns, the model predicts {}",
            targets.cols(),
            self.output_dim
        );
        assert_eq!(
            inputs.rows(),
            targets.rows(),
            "Ensemble: inputs and targets differ in rows"
        );
    }

    /// Refits the ensemble on all transitions so far: shuffles the rows with `rng`, holds out
    /// `min(holdout_fraction · n, max_holdout)` of them, refits the normalisers on the rest, takes
    /// `steps` gradient steps (each member its own random batch, members side by side on `pool`),
    /// then picks the elites by holdout MSE.
    ///
    /// # Panics
    /// If the shapes disagree with the model, or there are no rows.
    pub fn fit<R: Rng + ?Sized>(
        &mut self,
        inputs: &Matrix,
        targets: &Matrix,
        steps: usize,
        rng: &mut R,
        pool: &Pool,
    ) -> FitReport {
        self.fit_with_progress(inputs, targets, steps, rng, pool, &mut |_, _| {})
    }

    /// [`fit`](Self::fit), calling `progress(step, steps)` after every gradient step (a refit takes
    /// seconds; the caller can drive a progress bar). Same results as `fit`.
    pub fn fit_with_progress<R: Rng + ?Sized>(
        &mut self,
        inputs: &Matrix,
        targets: &Matrix,
        steps: usize,
        rng: &mut R,
        pool: &Pool,
        progress: &mut dyn FnMut(usize, usize),
    ) -> FitReport {
        self.check_data(inputs, targets);
        let n = inputs.rows();
        assert!(n > 0, "Ensemble::fit: no data");
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(rng);
        let mut n_hold = ((n as f64 * f64::from(self.config.holdout_fraction)) as usize)
            .min(self.config.max_holdout);
        if n_hold >= n {
            n_hold = 0;
        }
        let (holdout, train) = order.split_at(n_hold);
        self.input_norm = Normalizer::fit(inputs, train);
        self.target_norm = Normalizer::fit(targets, train);
        let mut last = Vec::new();
        for step in 0..steps {
            last = self.train_step(inputs, targets, train, rng, pool);
            progress(step + 1, steps);
        }
        let eval_rows = if holdout.is_empty() { train } else { holdout };
        let holdout_mse = self.evaluate_mse(inputs, targets, eval_rows, pool);
        self.set_elites_from_losses(&holdout_mse);
        FitReport {
            steps,
            train_rows: train.len(),
            holdout_rows: holdout.len(),
            last_nll: if last.is_empty() {
                f32::NAN
            } else {
                last.iter().map(|p| p.nll).sum::<f32>() / last.len() as f32
            },
            holdout_mse,
            elites: self.elites.clone(),
        }
    }

    /// One gradient step of every member on its own batch of `batch_size` rows drawn (with
    /// replacement, member after member, from `rng`) among `rows`; the members run side by side on
    /// `pool`. Uses the current normalisers. Returns each member's loss parts.
    ///
    /// # Panics
    /// If `rows` is empty or the shapes disagree.
    pub fn train_step<R: Rng + ?Sized>(
        &mut self,
        inputs: &Matrix,
        targets: &Matrix,
        rows: &[usize],
        rng: &mut R,
        pool: &Pool,
    ) -> Vec<NllParts> {
        self.check_data(inputs, targets);
        assert!(!rows.is_empty(), "Ensemble::train_step: no rows");
        // All random draws happen here, in a fixed order, before any thread starts.
        for m in &mut self.members {
            m.work.rows.clear();
            m.work
                .rows
                .extend((0..self.config.batch_size).map(|_| rows[rng.random_range(0..rows.len())]));
        }
        let data = Data {
            inputs,
            targets,
            input_norm: &self.input_norm,
            target_norm: &self.target_norm,
        };
        let bound_weight = self.config.log_var_bound_weight;
        let mut parts = vec![
            NllParts {
                nll: 0.0,
                bound_penalty: 0.0
            };
            self.members.len()
        ];
        let mut jobs: Vec<(&mut Member, &mut NllParts)> =
            self.members.iter_mut().zip(parts.iter_mut()).collect();
        pool.for_each_mut(&mut jobs, |_, (m, out)| {
            **out = m.train_step(&data, bound_weight)
        });
        parts
    }

    /// Each member's MSE of the mean on `rows` (normalised target space), members side by side.
    pub fn evaluate_mse(
        &mut self,
        inputs: &Matrix,
        targets: &Matrix,
        rows: &[usize],
        pool: &Pool,
    ) -> Vec<f32> {
        self.check_data(inputs, targets);
        let data = Data {
            inputs,
            targets,
            input_norm: &self.input_norm,
            target_norm: &self.target_norm,
        };
        let mut losses = vec![0.0f32; self.members.len()];
        let mut jobs: Vec<(&mut Member, &mut f32)> =
            self.members.iter_mut().zip(losses.iter_mut()).collect();
        pool.for_each_mut(&mut jobs, |_, (m, out)| **out = m.mse(&data, rows));
        losses
    }

    /// Keeps the `elites` members with the lowest `losses` (ties: lower index), best first.
    /// A NaN loss sorts last.
    ///
    /// # Panics
    /// If `losses` does not have one value per member.
    pub fn set_elites_from_losses(&mut self, losses: &[f32]) {
        assert_eq!(losses.len(), self.members.len(), "one loss per member");
        let mut order: Vec<usize> = (0..losses.len()).collect();
        let key = |i: usize| {
            if losses[i].is_nan() {
                f32::INFINITY
            } else {
                losses[i]
            }
        };
        order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
        order.truncate(self.config.elites);
        self.elites = order;
    }

    /// Predicts `[s, a]` rows (raw units): each row picks one elite uniformly with `rng` (all rows
    /// first), then the Gaussian sample draws one `N(0, 1)` per output value in row-major order.
    ///
    /// # Panics
    /// If `inputs` has the wrong number of columns.
    pub fn predict<R: Rng + ?Sized>(&mut self, inputs: &Matrix, rng: &mut R, out: &mut Prediction) {
        assert_eq!(
            inputs.cols(),
            self.input_dim,
            "Ensemble::predict: input width"
        );
        let (n, d) = (inputs.rows(), self.output_dim);
        out.member.clear();
        out.member
            .extend((0..n).map(|_| self.elites[rng.random_range(0..self.elites.len())]));
        out.mean.resize(n, d);
        out.std.resize(n, d);
        let w = &mut self.scratch;
        for &e in &self.elites {
            w.rows.clear();
            w.rows.extend((0..n).filter(|&r| out.member[r] == e));
            if w.rows.is_empty() {
                continue;
            }
            w.x.gather_rows(inputs, &w.rows);
            self.input_norm.normalize(&mut w.x);
            let m = &self.members[e];
            let raw = m.net.forward(&w.x, &mut w.cache);
            for (i, &r) in w.rows.iter().enumerate() {
                let o = raw.row(i);
                for j in 0..d {
                    let (l, _, _) = bounded_log_var(o[d + j], m.max_log_var[j], m.min_log_var[j]);
                    let (mu, sd) = (self.target_norm.mean[j], self.target_norm.std[j]);
                    out.mean.set(r, j, o[j] * sd + mu);
                    out.std.set(r, j, (0.5 * l).exp() * sd);
                }
            }
        }
        out.sample.resize(n, d);
        for r in 0..n {
            for j in 0..d {
                let eps = standard_normal(rng);
                out.sample
                    .set(r, j, out.mean.get(r, j) + out.std.get(r, j) * eps);
            }
        }
    }
}
