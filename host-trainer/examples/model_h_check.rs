//! Does the dynamics model predict how the constraint changes in one step? (issue 16's diagnosis:
//! the DRC learns the velocity's effect from real rows alone, not from model rows.)
//!
//! `cargo run --release -p host-trainer --example model_h_check -- RUN_DIR [TRANSITIONS [REFIT_STEPS [DELTA_STEPS]]]`
//!
//! With `REFIT_STEPS`, the model first takes that many more gradient steps on the real buffer;
//! with `DELTA_STEPS`, a fresh ensemble that also predicts `Δh` is fitted that long and scored.
//!
//! For real transitions near a hazard (`h(s) > −0.5`), compares the plant's one-step change of
//! `h` (read off the lidar, `Task::observed_constraint`) with the change the run's model predicts:
//! from its mean next observation, and from the sample a rollout stores (`mean + std·ε`).

use anyhow::{Context, Result};
use host_trainer::experiment::{ensemble_config, h_source, load_state, task_id};
use host_trainer::model::Ensemble;
use host_trainer::model::Prediction;
use host_trainer::nn::Matrix;
use host_trainer::nn::Pool;
use host_trainer::rollout::{model_data, HSource};
use host_trainer::seeds::{Seeds, Stream};
use host_trainer::truth::correlation;
use tasks::EpisodeMode;

fn max_h(v: Option<Vec<f32>>) -> f32 {
    v.map_or(f32::NEG_INFINITY, |v| {
        v.into_iter().fold(f32::NEG_INFINITY, f32::max)
    })
}

fn stats(name: &str, real: &[f64], pred: &[f64]) {
    let n = real.len() as f64;
    let err: Vec<f64> = real.iter().zip(pred).map(|(r, p)| p - r).collect();
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let (mr, mp) = (real.iter().sum::<f64>() / n, pred.iter().sum::<f64>() / n);
    let cov: f64 = real
        .iter()
        .zip(pred)
        .map(|(r, p)| (r - mr) * (p - mp))
        .sum::<f64>()
        / n;
    let var: f64 = real.iter().map(|r| (r - mr).powi(2)).sum::<f64>() / n;
    println!(
        "{name}: corr {:.3}, slope {:.3}, rms error {:.5} (the plant's Δh: rms {:.5})",
        correlation(real, pred),
        cov / var,
        rms,
        (real.iter().map(|r| r * r).sum::<f64>() / n).sqrt()
    );
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let run = std::path::PathBuf::from(args.next().context("usage: model_h_check RUN_DIR [N]")?);
    let want: usize = args.next().map_or(Ok(4000), |s| s.parse())?;
    let refit: usize = args.next().map_or(Ok(0), |s| s.parse())?;
    let delta_steps: usize = args.next().map_or(Ok(0), |s| s.parse())?;
    let mut state = load_state(&run)?;
    let task = tasks::make(task_id(&state.config)?, EpisodeMode::Eval);
    if refit > 0 {
        // more gradient steps on the same real buffer: is the model short of training?
        let spec = task.spec();
        let source = h_source(&state.config, spec);
        let (x, y) = model_data(
            &state.real,
            spec.act_dim,
            spec.n_constraints,
            source,
            task.as_ref(),
        );
        let t0 = std::time::Instant::now();
        let mut rng = Seeds::new(2).rng(Stream::Model);
        let report = state.model.fit(&x, &y, refit, &mut rng, &Pool::new(1));
        println!(
            "refit {refit} steps in {:.1} s, last NLL {:.3}",
            t0.elapsed().as_secs_f64(),
            report.last_nll
        );
    }
    let batch = state.real.all();
    let (o, a) = (batch.obs.len() / batch.n, batch.act.len() / batch.n);
    let mut picked = Vec::new();
    for i in 0..batch.n {
        let s = &batch.obs[i * o..(i + 1) * o];
        if max_h(task.observed_constraint(s)) > -0.5 && batch.terminal[i] < 0.5 {
            picked.push(i);
        }
        if picked.len() == want {
            break;
        }
    }
    let mut x = Matrix::zeros(picked.len(), o + a);
    for (r, &i) in picked.iter().enumerate() {
        let row = x.row_mut(r);
        row[..o].copy_from_slice(&batch.obs[i * o..(i + 1) * o]);
        row[o..].copy_from_slice(&batch.act[i * a..(i + 1) * a]);
    }
    let mut p = Prediction::default();
    let mut rng = Seeds::new(1).rng(Stream::Rollout);
    state.model.predict(&x, &mut rng, &mut p);
    let (mut real, mut mean, mut sample) = (Vec::new(), Vec::new(), Vec::new());
    for (r, &i) in picked.iter().enumerate() {
        let s = &batch.obs[i * o..(i + 1) * o];
        let h0 = max_h(task.observed_constraint(s));
        let h1 = max_h(task.observed_constraint(&batch.next_obs[i * o..(i + 1) * o]));
        let next = |m: &Matrix| -> Vec<f32> { (0..o).map(|j| s[j] + m.get(r, j)).collect() };
        real.push(f64::from(h1 - h0));
        mean.push(f64::from(
            max_h(task.observed_constraint(&next(&p.mean))) - h0,
        ));
        sample.push(f64::from(
            max_h(task.observed_constraint(&next(&p.sample))) - h0,
        ));
    }
    println!(
        "{} real transitions near a hazard of {}:",
        picked.len(),
        run.display()
    );
    stats("model mean", &real, &mean);
    stats("model sample (what rollouts store)", &real, &sample);
    if h_source(&state.config, task.spec()) == HSource::ObservedDelta {
        // the run's own model predicts Δh: what its rollouts store
        let c = o + 1;
        let own = |m: &Matrix| -> Vec<f64> {
            (0..picked.len()).map(|r| f64::from(m.get(r, c))).collect()
        };
        stats("the run's Δh output, mean", &real, &own(&p.mean));
        stats(
            "the run's Δh output, sample (what rollouts store)",
            &real,
            &own(&p.sample),
        );
    }
    if delta_steps > 0 {
        // A fresh ensemble with one more output, the one-step change of the observed h: can a
        // model predict Δh directly where reading it off the predicted lidar fails?
        let spec = task.spec();
        let (x_all, y_obs) = model_data(
            &state.real,
            spec.act_dim,
            spec.n_constraints,
            HSource::PredictedObs,
            task.as_ref(),
        );
        let mut y_all = Matrix::zeros(y_obs.rows(), y_obs.cols() + 1);
        for i in 0..batch.n {
            let s = &batch.obs[i * o..(i + 1) * o];
            let dh = max_h(task.observed_constraint(&batch.next_obs[i * o..(i + 1) * o]))
                - max_h(task.observed_constraint(s));
            let row = y_all.row_mut(i);
            row[..y_obs.cols()].copy_from_slice(y_obs.row(i));
            row[y_obs.cols()] = if dh.is_finite() { dh } else { 0.0 };
        }
        let mut rng = Seeds::new(3).rng(Stream::Model);
        let mut model = Ensemble::new(
            ensemble_config(&state.config),
            o + a,
            y_all.cols(),
            &mut rng,
        );
        let t0 = std::time::Instant::now();
        model.fit(&x_all, &y_all, delta_steps, &mut rng, &Pool::new(1));
        println!(
            "a fresh ensemble predicting Δh too, {delta_steps} steps ({:.1} s):",
            t0.elapsed().as_secs_f64()
        );
        model.predict(&x, &mut rng, &mut p);
        let c = y_all.cols() - 1;
        let mean: Vec<f64> = (0..picked.len())
            .map(|r| f64::from(p.mean.get(r, c)))
            .collect();
        let sample: Vec<f64> = (0..picked.len())
            .map(|r| f64::from(p.sample.get(r, c)))
            .collect();
        stats("  its Δh, mean", &real, &mean);
        stats("  its Δh, sample", &real, &sample);
    }
    Ok(())
}
