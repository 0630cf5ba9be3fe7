//! How much of the main policy's action gradient (eq. 19) is the reward's and how much the
//! penalty's, on the states a run visited (issue 16's diagnosis, item 1).
//!
//! `cargo run --release -p host-trainer --example actor_split -- RUN_DIR [ROWS]`
//!
//! Loads `RUN_DIR`'s checkpoint, draws `ROWS` (default 4096) states from its real buffer and
//! prints, by band of `Z_β(s, a_h)` (the certificate at the shield's action, in training
//! units), the rms of `−∂Q/∂a` and of `λ(s)·∂Z_β/∂a` (both critics), the share of rows where the
//! penalty's part is the larger, and their mean cosine (−1: the penalty pulls straight against
//! the reward).

use anyhow::{Context, Result};
use host_trainer::agents::drpo::ActionGradSplit;
use host_trainer::experiment::load_state;
use host_trainer::nn::{standard_normal, Matrix};
use host_trainer::seeds::{Seeds, Stream};

/// Bands of `Z_β(s, a_h)` (upper edges; the last is open).
const BANDS: [f32; 4] = [-10.0, -5.0, 0.0, f32::INFINITY];

fn norm(v: &[f32]) -> f64 {
    v.iter()
        .map(|&x| f64::from(x) * f64::from(x))
        .sum::<f64>()
        .sqrt()
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: actor_split RUN_DIR [ROWS]";
    let run = std::path::PathBuf::from(args.next().context(usage)?);
    let rows: usize = args.next().map_or(Ok(4096), |s| s.parse())?;
    let state = load_state(&run)?;
    let mut rng = Seeds::new(state.config.seed).rng(Stream::Update);
    let batch = state.real.sample(rows, &mut rng);
    let o = batch.obs.len() / batch.n;
    let a_dim = batch.act.len() / batch.n;
    let obs = Matrix::from_vec(batch.n, o, batch.obs.clone());
    let eps: Vec<f32> = (0..batch.n * a_dim)
        .map(|_| standard_normal(&mut rng))
        .collect();
    let mut all: Vec<ActionGradSplit> = Vec::new();
    for k in 0..2 {
        all.extend(
            state
                .agent
                .action_gradient_split(&obs, &eps, k)
                .context("the run has no certificate")?,
        );
    }
    println!(
        "{}: {} real states × 2 critics, after {} critic updates\n",
        run.display(),
        batch.n,
        state.agent.updates
    );
    println!("| Z_β(s, a_h) band | rows | mean λ | rms −∂Q/∂a | rms λ·∂Z/∂a | penalty larger | mean cosine |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    let mut low = f32::NEG_INFINITY;
    for &high in &BANDS {
        let band: Vec<&ActionGradSplit> = all
            .iter()
            .filter(|s| s.z_h > low && s.z_h <= high)
            .collect();
        let label = format!("({low}, {high}]");
        low = high;
        if band.is_empty() {
            println!("| {label} | 0 | – | – | – | – | – |");
            continue;
        }
        let m = band.len() as f64;
        let rms = |f: &dyn Fn(&ActionGradSplit) -> f64| {
            (band.iter().map(|s| f(s).powi(2)).sum::<f64>() / m).sqrt()
        };
        let larger = band
            .iter()
            .filter(|s| norm(&s.constraint) > norm(&s.reward))
            .count();
        let cos: Vec<f64> = band
            .iter()
            .filter_map(|s| {
                let d = norm(&s.reward) * norm(&s.constraint);
                let dot: f64 = s
                    .reward
                    .iter()
                    .zip(&s.constraint)
                    .map(|(&x, &y)| f64::from(x) * f64::from(y))
                    .sum();
                (d > 0.0).then(|| dot / d)
            })
            .collect();
        println!(
            "| {label} | {} | {:.2} | {:.4} | {:.4} | {:.0} % | {} |",
            band.len(),
            band.iter().map(|s| f64::from(s.lambda)).sum::<f64>() / m,
            rms(&|s| norm(&s.reward)),
            rms(&|s| norm(&s.constraint)),
            100.0 * larger as f64 / m,
            if cos.is_empty() {
                "–".to_string()
            } else {
                format!("{:.2}", cos.iter().sum::<f64>() / cos.len() as f64)
            }
        );
    }
    Ok(())
}
