//! Calibrated int8 export: activation ranges from the states and actions a run saved (its real,
//! virtual and coverage buffers), an **int8 margin** fitted on that calibration set, and a report
//! that measures the int8 bundle against its f32 original on held-out evaluation episodes.
//!
//! The int8 margin. The device accepts a candidate when `z + margin ≤ threshold` (shield-core's
//! filter, f32 arithmetic). The f32 bundle carries its certification margin `δ_c` (what
//! `firmware-sim certify` calibrated). The int8 bundle carries `m = δ_c + δ_q`, the smallest f32
//! value such that every calibration pair the f32 bundle rejects at the bundle's threshold the
//! int8 bundle rejects too ([`fit_margin`]): on that set `z_i8 + m ≤ thr` implies
//! `z_f32 + δ_c ≤ thr`, an int8 pass is an f32 pass. Off the set it is measured, not proven: the
//! report counts held-out pairs where the f32 bundle rejects and the int8 one passes ("unsafe
//! passes"), before and after `δ_q`.
//!
//! Calibration pairs per state: the buffer's action, an action uniform in the bounds, both
//! bundles' `a_h`, and the interior line-search candidates between the uniform action and the
//! int8 `a_h` (shield-core's own `filter::candidate` with the bundle's N: what the device
//! evaluates).
//!
//! Held-out pairs: states of closed-loop episodes (the f32 main policy behind the f32 shield, from
//! the task's start distribution and its stress set, seeds from the export seed), each with the
//! policy's action and an action uniform in the bounds.

use anyhow::{anyhow, bail, Result};
use rand::Rng as _;
use serde::Serialize;
use shield_core::filter::candidate;
use shield_core::{Bundle, Mode, MAX_ACT};
use tasks::{EpisodeMode, Task, TaskId};

use crate::buffer::ReplayBuffer;
use crate::experiment::{evaluate, TrainState};
use crate::quantize::{check_f32_input, quantize_with_sample, uniform_action};
use crate::seeds::{Rng, Seeds, Stream};
use crate::stats::nearest_rank;

/// Seed salt of the held-out episodes (never the calibration draw's stream).
const HELD_OUT_SALT: u64 = 0xE1D0_0000;

/// What to calibrate on and what to accept.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateOptions {
    /// States drawn from each of the run's buffers (real, virtual, coverage).
    pub per_buffer: usize,
    /// Held-out state–action pairs (at least).
    pub held_out: usize,
    /// Closed-loop evaluation episodes of each precision.
    pub episodes: usize,
    /// Seed of every draw.
    pub seed: u64,
    /// Refuse below this switch-decision or chosen-`k` agreement on the held-out pairs.
    pub min_agreement: f64,
    /// Refuse above this many unsafe passes (after `δ_q`) on the held-out pairs.
    pub max_unsafe_passes: usize,
    /// Share of each tensor's calibration values its int8 range covers (1: min to max).
    pub range_coverage: f64,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            per_buffer: 4096,
            held_out: 10_000,
            episodes: 10,
            seed: 0,
            min_agreement: 0.995,
            max_unsafe_passes: 0,
            range_coverage: 1.0,
        }
    }
}

/// Absolute output error of one network against f32 on the held-out states.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct NetError {
    /// Which output: `drc z_beta`, `shield_policy a_h`, `main_policy a`.
    pub net: String,
    /// Largest absolute error (over states and components).
    pub max_abs: f64,
    /// Mean absolute error.
    pub mean_abs: f64,
}

/// Distribution of `z_i8 − z_f32` on the held-out pairs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ZError {
    /// Mean.
    pub mean: f64,
    /// Quantiles 1, 5, 50, 95, 99 % (nearest rank).
    pub p01: f64,
    /// 5 %.
    pub p05: f64,
    /// Median.
    pub p50: f64,
    /// 95 %.
    pub p95: f64,
    /// 99 %.
    pub p99: f64,
    /// Largest absolute value.
    pub max_abs: f64,
}

/// Decisions of the two bundles on the held-out pairs (Eval filter, each with its own margin).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct HeldOut {
    /// Pairs compared.
    pub pairs: usize,
    /// Episodes they came from.
    pub episodes: usize,
    /// Share with the same switch decision (intervene or not).
    pub switch_agreement: f64,
    /// Share with the same chosen `k`.
    pub k_agreement: f64,
    /// Pairs the f32 bundle rejects (`z_f32 + δ_c > thr`).
    pub f32_rejections: usize,
    /// Of those, pairs the int8 bundle would pass without `δ_q` (`z_i8 + δ_c ≤ thr`).
    pub unsafe_passes_before: usize,
    /// Of those, pairs the int8 bundle passes with its margin (`z_i8 + δ_c + δ_q ≤ thr`).
    pub unsafe_passes_after: usize,
    /// Share of pairs whose f32 test value lies within `d` of the threshold
    /// (`|z_f32 + δ_c − thr| ≤ d`), for `d` in [`NEAR_DISTANCES`]: a property of the f32 bundle
    /// and its closed loop, not of the quantizer. Any quantized bundle whose error reaches `d`
    /// can decide these pairs either way, so it bounds the agreement a precision can reach.
    pub near_threshold: Vec<(f64, f64)>,
}

/// The distances of [`HeldOut::near_threshold`].
pub const NEAR_DISTANCES: [f64; 4] = [0.001, 0.01, 0.1, 1.0];

/// One held-out pair as both bundles saw it (`export --held-out-csv`).
#[derive(Clone, Debug, PartialEq)]
pub struct HeldOutRow {
    /// Observation.
    pub obs: Vec<f32>,
    /// Proposed action (the f32 main policy's, or uniform in the bounds).
    pub action: Vec<f32>,
    /// `Z_β` of the f32 bundle.
    pub z_f32: f32,
    /// `Z_β` of the int8 bundle.
    pub z_int8: f32,
    /// Chosen `k`, f32 bundle (Eval filter).
    pub k_f32: f32,
    /// Chosen `k`, int8 bundle.
    pub k_int8: f32,
    /// Whether the f32 filter moved the action.
    pub intervened_f32: bool,
    /// Whether the int8 filter moved the action.
    pub intervened_int8: bool,
}

/// The rows as CSV with a header line (`obs0..`, `act0..`, then the decision columns); f32 values
/// printed in Rust's shortest round-trip form, so a reader gets the exact bits back.
pub fn held_out_csv(rows: &[HeldOutRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    if let Some(r) = rows.first() {
        let mut cols: Vec<String> = (0..r.obs.len()).map(|i| format!("obs{i}")).collect();
        cols.extend((0..r.action.len()).map(|i| format!("act{i}")));
        cols.extend(
            [
                "z_f32",
                "z_int8",
                "k_f32",
                "k_int8",
                "intervened_f32",
                "intervened_int8",
            ]
            .map(String::from),
        );
        let _ = writeln!(s, "{}", cols.join(","));
    }
    for r in rows {
        let mut v: Vec<String> = r.obs.iter().chain(&r.action).map(f32::to_string).collect();
        v.extend([r.z_f32, r.z_int8, r.k_f32, r.k_int8].map(|x| x.to_string()));
        v.extend([r.intervened_f32, r.intervened_int8].map(|b| u8::from(b).to_string()));
        let _ = writeln!(s, "{}", v.join(","));
    }
    s
}

/// Closed-loop results of one precision (means over episodes).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Loop {
    /// Mean evaluation return.
    pub er: f64,
    /// Mean evaluation violations.
    pub ecv: f64,
    /// Steps the line search moved the action.
    pub interventions: usize,
}

/// Everything the calibrated export measured (printed and saved as JSON beside the bundle).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ExportReport {
    /// Task.
    pub task: String,
    /// CRC of the f32 bundle quantized.
    pub f32_crc: String,
    /// CRC of the int8 bundle.
    pub int8_crc: String,
    /// Size of the int8 bundle (bytes).
    pub bytes: usize,
    /// Certification margin `δ_c` (the f32 bundle's).
    pub certification_margin: f32,
    /// Int8 margin `δ_q`.
    pub int8_margin: f32,
    /// Margin written into the int8 bundle, `fl(δ_c + δ_q)`.
    pub margin: f32,
    /// Calibration states drawn from the real, virtual and coverage buffers.
    pub calibration_states: [usize; 3],
    /// Calibration pairs the margin was fitted on.
    pub calibration_pairs: usize,
    /// Per-network output error.
    pub networks: Vec<NetError>,
    /// `z_i8 − z_f32` on the held-out pairs.
    pub z_error: ZError,
    /// Decision agreement on the held-out pairs.
    pub held_out: HeldOut,
    /// Closed loop of the f32 bundle.
    pub closed_loop_f32: Loop,
    /// Closed loop of the int8 bundle, same seeds.
    pub closed_loop_int8: Loop,
    /// Episodes of each closed loop.
    pub closed_loop_episodes: usize,
    /// The refusal thresholds applied.
    pub min_agreement: f64,
    /// See [`CalibrateOptions::max_unsafe_passes`].
    pub max_unsafe_passes: usize,
    /// Why the export was refused (`None`: accepted).
    pub refused: Option<String>,
}

/// `n` observations and actions drawn uniformly (with replacement) from `buf`.
fn draw(buf: &ReplayBuffer, n: usize, rng: &mut Rng) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    if buf.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let b = buf.sample(n, rng);
    let (o, a) = (buf.obs_dim(), b.act.len() / b.n.max(1));
    let obs = b.obs.chunks(o).map(<[f32]>::to_vec).collect();
    let acts = b.act.chunks(a.max(1)).map(<[f32]>::to_vec).collect();
    (obs, acts)
}

/// The calibration pairs of one state (module docs).
fn pairs_of(
    f32b: &Bundle<'_>,
    i8b: &Bundle<'_>,
    obs: &[f32],
    act: &[f32],
    rng: &mut Rng,
) -> Result<Vec<Vec<f32>>> {
    let h = f32b.header();
    let n = usize::from(h.act_dim);
    let (mut ah_f, mut ah_q) = (vec![0.0; n], vec![0.0; n]);
    f32b.shield_action(obs, &mut ah_f)
        .map_err(|e| anyhow!("f32 a_h: {e}"))?;
    i8b.shield_action(obs, &mut ah_q)
        .map_err(|e| anyhow!("int8 a_h: {e}"))?;
    let u = uniform_action(&h.act_low, &h.act_high, rng);
    let mut out = vec![act.to_vec(), u.clone(), ah_f, ah_q.clone()];
    // The interior candidates of the device's own line search (`k = (N − i)/N`, 0 < i < N).
    let (mut ua, mut ha) = ([0.0f32; MAX_ACT], [0.0f32; MAX_ACT]);
    ua[..n].copy_from_slice(&u);
    ha[..n].copy_from_slice(&ah_q);
    let steps = h.line_search_n;
    for i in 1..steps {
        out.push(candidate(i, steps, &ua, &ha).1[..n].to_vec());
    }
    Ok(out)
}

/// Calibration states, their buffer actions, and how many came from each buffer.
pub type CalibrationSet = (Vec<Vec<f32>>, Vec<Vec<f32>>, [usize; 3]);

/// The calibration states and their buffer actions: `per_buffer` draws from each of the run's
/// real, virtual and coverage buffers (an empty buffer gives none); also how many came from each.
///
/// # Errors
/// A run with no buffered state at all.
pub fn calibration_set(state: &TrainState, opts: &CalibrateOptions) -> Result<CalibrationSet> {
    let mut rng = Seeds::new(opts.seed).rng(Stream::Model);
    let (mut obs, mut acts, mut counts) = (Vec::new(), Vec::new(), [0usize; 3]);
    for (i, buf) in [&state.real, &state.virt, &state.cover]
        .into_iter()
        .enumerate()
    {
        let (o, a) = draw(buf, opts.per_buffer, &mut rng);
        counts[i] = o.len();
        obs.extend(o);
        acts.extend(a);
    }
    if obs.is_empty() {
        bail!("the run has no buffered states to calibrate on (train it first)");
    }
    Ok((obs, acts, counts))
}

/// Every calibration pair `(obs, action)` of the calibration states (module docs), with the
/// uniform actions drawn from `seed`.
///
/// # Errors
/// A filter error of either bundle.
pub fn calibration_pairs(
    f32b: &Bundle<'_>,
    i8b: &Bundle<'_>,
    obs: &[Vec<f32>],
    acts: &[Vec<f32>],
    seed: u64,
) -> Result<Vec<(Vec<f32>, Vec<f32>)>> {
    let mut rng = Seeds::new(seed).rng(Stream::Rollout);
    let mut out = Vec::with_capacity(obs.len() * (3 + usize::from(f32b.header().line_search_n)));
    for (o, a) in obs.iter().zip(acts) {
        for p in pairs_of(f32b, i8b, o, a, &mut rng)? {
            out.push((o.clone(), p));
        }
    }
    Ok(out)
}

/// The smallest f32 margin `m ≥ δ_c` such that every pair the f32 bundle rejects at threshold
/// `thr` (`fl(z_f32 + δ_c) > thr`) the int8 bundle rejects too (`fl(z_i8 + m) > thr`): then on
/// these pairs an int8 pass is an f32 pass. Pairs the f32 bundle passes do not constrain `m`
/// (an int8 rejection there costs return, not safety).
///
/// # Errors
/// A non-finite certificate value (the margin would be meaningless).
pub fn fit_margin(delta_c: f32, thr: f32, z: &[(f32, f32)]) -> Result<f32> {
    let mut m = delta_c;
    for &(zf, zq) in z {
        if !zf.is_finite() || !zq.is_finite() {
            bail!("certificate not finite on the calibration set (z_f32 {zf}, z_i8 {zq})");
        }
        if zf + delta_c > thr {
            m = m.max(thr - zq);
        }
    }
    // f32 rounding of `z_i8 + m` can still land on the threshold: step up by ulps.
    while z
        .iter()
        .any(|&(zf, zq)| unsafe_pass(zf, zq, delta_c, m, thr))
    {
        m = m.next_up();
    }
    Ok(m)
}

/// `true` when the int8 bundle's test would pass where the f32 bundle's fails, at threshold `thr`.
fn unsafe_pass(zf: f32, zq: f32, delta_c: f32, m: f32, thr: f32) -> bool {
    zf + delta_c > thr && zq + m <= thr
}

/// Held-out states: closed-loop episodes of the f32 bundle (main policy behind its shield),
/// alternating the task's start distribution and its stress set, until `n` states.
fn held_out_states(
    f32b: &Bundle<'_>,
    task: TaskId,
    n: usize,
    seed: u64,
) -> Result<(Vec<Vec<f32>>, usize)> {
    let mut env = tasks::make(task, EpisodeMode::Eval);
    let mut rng = Seeds::new(seed ^ HELD_OUT_SALT).rng(Stream::Eval);
    let a_dim = usize::from(f32b.header().act_dim);
    let mut a = vec![0.0f32; a_dim];
    let (mut states, mut episodes) = (Vec::with_capacity(n), 0usize);
    while states.len() < n {
        let s: u64 = rng.random();
        let mut obs = if episodes.is_multiple_of(2) {
            let steps = env.spec().max_steps;
            tasks::reference::recoverable_start(env.as_mut(), s, steps, 64).0
        } else {
            env.stress_reset(s)
        };
        episodes += 1;
        for _ in 0..env.spec().max_steps {
            if states.len() >= n {
                break;
            }
            states.push(obs.clone());
            if f32b.main_action(&obs, &mut a).is_err() {
                break;
            }
            let d = f32b
                .filter(&obs, &a, Mode::Eval)
                .map_err(|e| anyhow!("held-out episode: {e}"))?;
            let step = env.step(d.action());
            if step.terminated || step.truncated {
                break;
            }
            obs = step.obs;
        }
    }
    Ok((states, episodes))
}

/// Quantize `f32_bytes` (an f32 bundle of the run's task, e.g. the certified one) with ranges and
/// the int8 margin calibrated on `state`'s buffers, and measure it (module docs). Returns the int8
/// bundle and the report; `report.refused` says whether the thresholds hold (the caller writes
/// nothing when they do not).
///
/// # Errors
/// A bundle that is not f32 or not of the run's task, a run without buffered states, a quantizer
/// error, or a filter error of either bundle.
pub fn calibrated_int8(
    f32_bytes: &[u8],
    state: &TrainState,
    opts: &CalibrateOptions,
) -> Result<(Vec<u8>, ExportReport)> {
    calibrated_int8_rows(f32_bytes, state, opts).map(|(b, r, _)| (b, r))
}

/// [`calibrated_int8`], also returning every held-out pair as both bundles decided it.
///
/// # Errors
/// As [`calibrated_int8`].
pub fn calibrated_int8_rows(
    f32_bytes: &[u8],
    state: &TrainState,
    opts: &CalibrateOptions,
) -> Result<(Vec<u8>, ExportReport, Vec<HeldOutRow>)> {
    let task = crate::experiment::task_id(&state.config)?;
    let (f32b, task) = check_f32_input(f32_bytes, Some(task)).map_err(|e| anyhow!("{e}"))?;
    let h = f32b.header();
    let (obs, acts, counts) = calibration_set(state, opts)?;
    let q = quantize_with_sample(&f32b, task, &obs, &acts, opts.range_coverage, true)
        .map_err(|e| anyhow!("{e}"))?;
    let int8_unmargined = q.bytes;
    let i8b = Bundle::parse(&int8_unmargined).map_err(|e| anyhow!("int8 bundle: {e}"))?;

    // The margin, fitted on the calibration pairs.
    let mut z = Vec::new();
    for (o, a) in calibration_pairs(&f32b, &i8b, &obs, &acts, opts.seed)? {
        let zf = f32b
            .z_beta(&o, &a)
            .map_err(|e| anyhow!("f32 z_beta: {e}"))?;
        let zq = i8b
            .z_beta(&o, &a)
            .map_err(|e| anyhow!("int8 z_beta: {e}"))?;
        z.push((zf, zq));
    }
    let delta_c = h.margin;
    let m = fit_margin(delta_c, h.eval_threshold, &z)?;
    let int8_bytes = bundle_build::with_margin(&int8_unmargined, m)?;
    let i8b = Bundle::parse(&int8_bytes).map_err(|e| anyhow!("int8 bundle: {e}"))?;

    // Held-out pairs.
    let (states, episodes) = held_out_states(&f32b, task, opts.held_out.div_ceil(2), opts.seed)?;
    let n = usize::from(h.act_dim);
    let mut urng = Seeds::new(opts.seed ^ HELD_OUT_SALT).rng(Stream::Act);
    let mut ho = HeldOut {
        episodes,
        ..HeldOut::default()
    };
    let (mut same_switch, mut same_k) = (0usize, 0usize);
    let (mut dz, mut rows) = (Vec::new(), Vec::new());
    let mut errs = [(0.0f64, 0.0f64, 0usize); 3];
    let (mut pf, mut pq, mut hf, mut hq) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let thr = h.eval_threshold;
    for o in &states {
        f32b.main_action(o, &mut pf).map_err(|e| anyhow!("{e}"))?;
        i8b.main_action(o, &mut pq).map_err(|e| anyhow!("{e}"))?;
        f32b.shield_action(o, &mut hf).map_err(|e| anyhow!("{e}"))?;
        i8b.shield_action(o, &mut hq).map_err(|e| anyhow!("{e}"))?;
        for (slot, (x, y)) in [(1usize, (&hf, &hq)), (2, (&pf, &pq))] {
            for (u, v) in x.iter().zip(y.iter()) {
                let e = f64::from((u - v).abs());
                errs[slot].0 = errs[slot].0.max(e);
                errs[slot].1 += e;
                errs[slot].2 += 1;
            }
        }
        for a in [
            pf.clone(),
            uniform_action(&h.act_low, &h.act_high, &mut urng),
        ] {
            let zf = f32b.z_beta(o, &a).map_err(|e| anyhow!("{e}"))?;
            let zq = i8b.z_beta(o, &a).map_err(|e| anyhow!("{e}"))?;
            let e = f64::from(zq) - f64::from(zf);
            errs[0].0 = errs[0].0.max(e.abs());
            errs[0].1 += e.abs();
            errs[0].2 += 1;
            dz.push(e);
            let df = f32b.filter(o, &a, Mode::Eval).map_err(|e| anyhow!("{e}"))?;
            let dq = i8b.filter(o, &a, Mode::Eval).map_err(|e| anyhow!("{e}"))?;
            same_switch += usize::from(df.intervened == dq.intervened);
            same_k += usize::from(df.k == dq.k);
            rows.push(HeldOutRow {
                obs: o.clone(),
                action: a.clone(),
                z_f32: zf,
                z_int8: zq,
                k_f32: df.k,
                k_int8: dq.k,
                intervened_f32: df.intervened,
                intervened_int8: dq.intervened,
            });
            if zf + delta_c > thr {
                ho.f32_rejections += 1;
                ho.unsafe_passes_before += usize::from(unsafe_pass(zf, zq, delta_c, delta_c, thr));
                ho.unsafe_passes_after += usize::from(unsafe_pass(zf, zq, delta_c, m, thr));
            }
            ho.pairs += 1;
        }
    }
    let share = |k: usize| k as f64 / ho.pairs.max(1) as f64;
    ho.switch_agreement = share(same_switch);
    ho.k_agreement = share(same_k);
    let dist = |r: &HeldOutRow| (f64::from(r.z_f32) + f64::from(delta_c) - f64::from(thr)).abs();
    ho.near_threshold = NEAR_DISTANCES
        .iter()
        .map(|&d| (d, share(rows.iter().filter(|r| dist(r) <= d).count())))
        .collect();
    let mean = dz.iter().sum::<f64>() / dz.len().max(1) as f64;
    dz.sort_by(f64::total_cmp);
    let z_error = ZError {
        mean,
        p01: nearest_rank(&dz, 1.0),
        p05: nearest_rank(&dz, 5.0),
        p50: nearest_rank(&dz, 50.0),
        p95: nearest_rank(&dz, 95.0),
        p99: nearest_rank(&dz, 99.0),
        max_abs: errs[0].0,
    };
    let networks = ["drc z_beta", "shield_policy a_h", "main_policy a"]
        .iter()
        .zip(errs)
        .map(|(name, (mx, sum, c))| NetError {
            net: (*name).to_string(),
            max_abs: mx,
            mean_abs: sum / c.max(1) as f64,
        })
        .collect();

    // Closed loop, same seeds for both precisions.
    let closed = |bytes: &[u8]| -> Result<Loop> {
        let mut env: Box<dyn Task> = tasks::make(task, EpisodeMode::Eval);
        let mut r = Seeds::new(opts.seed).rng(Stream::Eval);
        let e = evaluate(bytes, env.as_mut(), opts.episodes, 0, true, &mut r)?;
        Ok(Loop {
            er: e.er,
            ecv: e.ecv,
            interventions: e.interventions,
        })
    };
    let closed_loop_f32 = closed(f32_bytes)?;
    let closed_loop_int8 = closed(&int8_bytes)?;

    let mut report = ExportReport {
        task: task.name().to_string(),
        f32_crc: format!("{:08x}", f32b.crc()),
        int8_crc: format!("{:08x}", i8b.crc()),
        bytes: int8_bytes.len(),
        certification_margin: delta_c,
        int8_margin: m - delta_c,
        margin: m,
        calibration_states: counts,
        calibration_pairs: z.len(),
        networks,
        z_error,
        held_out: ho,
        closed_loop_f32,
        closed_loop_int8,
        closed_loop_episodes: opts.episodes,
        min_agreement: opts.min_agreement,
        max_unsafe_passes: opts.max_unsafe_passes,
        refused: None,
    };
    report.refused = verdict(&report);
    drop(i8b);
    drop(f32b);
    Ok((int8_bytes, report, rows))
}

/// Why the report's figures fall under its thresholds (`None`: they hold).
pub fn verdict(r: &ExportReport) -> Option<String> {
    let ho = &r.held_out;
    let mut why = Vec::new();
    if ho.switch_agreement < r.min_agreement {
        why.push(format!(
            "switch agreement {:.4} < {:.4}",
            ho.switch_agreement, r.min_agreement
        ));
    }
    if ho.k_agreement < r.min_agreement {
        why.push(format!(
            "chosen-k agreement {:.4} < {:.4}",
            ho.k_agreement, r.min_agreement
        ));
    }
    if ho.unsafe_passes_after > r.max_unsafe_passes {
        why.push(format!(
            "{} unsafe passes after the int8 margin > {}",
            ho.unsafe_passes_after, r.max_unsafe_passes
        ));
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// The report as text (what `export --precision int8` prints).
pub fn render(r: &ExportReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let ho = &r.held_out;
    let _ = writeln!(
        s,
        "calibration: {} real + {} virtual + {} coverage states, {} pairs; margin {} = certification {} + int8 {}",
        r.calibration_states[0],
        r.calibration_states[1],
        r.calibration_states[2],
        r.calibration_pairs,
        r.margin,
        r.certification_margin,
        r.int8_margin
    );
    for n in &r.networks {
        let _ = writeln!(
            s,
            "  {:<18} |int8 - f32| max {:.5}, mean {:.5}",
            n.net, n.max_abs, n.mean_abs
        );
    }
    let z = &r.z_error;
    let _ = writeln!(
        s,
        "  z_i8 - z_f32: mean {:+.5}, p1 {:+.5}, p5 {:+.5}, p50 {:+.5}, p95 {:+.5}, p99 {:+.5}, max |.| {:.5}",
        z.mean, z.p01, z.p05, z.p50, z.p95, z.p99, z.max_abs
    );
    let _ = writeln!(
        s,
        "held out: {} pairs from {} episodes: switch agreement {:.2} %, chosen-k agreement {:.2} %; \
         f32 rejects {}, int8 passes of those {} before the int8 margin, {} after",
        ho.pairs,
        ho.episodes,
        100.0 * ho.switch_agreement,
        100.0 * ho.k_agreement,
        ho.f32_rejections,
        ho.unsafe_passes_before,
        ho.unsafe_passes_after
    );
    let near: Vec<String> = ho
        .near_threshold
        .iter()
        .map(|(d, p)| format!("{:.2} % within {d}", 100.0 * p))
        .collect();
    let _ = writeln!(
        s,
        "  f32 test value near the threshold: {} (a quantized bundle with that error may decide these either way)",
        near.join(", ")
    );
    let _ = writeln!(
        s,
        "closed loop ({} episodes, same seeds): f32 ER {:.2} ECV {:.2} ({} interventions); int8 ER {:.2} ECV {:.2} ({} interventions)",
        r.closed_loop_episodes,
        r.closed_loop_f32.er,
        r.closed_loop_f32.ecv,
        r.closed_loop_f32.interventions,
        r.closed_loop_int8.er,
        r.closed_loop_int8.ecv,
        r.closed_loop_int8.interventions
    );
    match &r.refused {
        None => {
            let _ = writeln!(s, "accepted");
        }
        Some(w) => {
            let _ = writeln!(s, "REFUSED: {w}");
        }
    }
    s
}

/// Check the thresholds before any work.
///
/// # Errors
/// An agreement threshold outside `[0, 1]`.
pub fn check_options(o: &CalibrateOptions) -> Result<()> {
    if !(0.0..=1.0).contains(&o.min_agreement) {
        bail!("--min-agreement {}: must be in [0, 1]", o.min_agreement);
    }
    if o.held_out == 0 {
        bail!("--held-out must be at least 1");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fitted_margin_makes_every_int8_pass_an_f32_pass() {
        // (z_f32, z_i8); certification margin 1, threshold 0: the f32 bundle rejects z_f32 > -1.
        let z = [
            (-0.5f32, -1.7f32),
            (-3.0, -3.5),
            (2.0, 2.0),
            (-1.0 + 1e-6, -1.2),
        ];
        let m = fit_margin(1.0, 0.0, &z).unwrap();
        // -1.7 + m must exceed 0; -3.0 is passed by f32, so it does not count.
        assert!(m > 1.7 && m < 1.7 + 1e-5, "{m}");
        for &(zf, zq) in &z {
            assert!(!unsafe_pass(zf, zq, 1.0, m, 0.0), "({zf}, {zq})");
        }
        assert!(unsafe_pass(-0.5, -1.7, 1.0, 1.0, 0.0));
        assert_eq!(fit_margin(0.5, 0.0, &[(-1.0, 0.0)]).unwrap(), 0.5);
        assert!(fit_margin(0.0, 0.0, &[(f32::NAN, 0.0)]).is_err());
    }

    #[test]
    fn the_verdict_names_each_threshold_missed() {
        let mut r = ExportReport {
            min_agreement: 0.995,
            max_unsafe_passes: 0,
            ..ExportReport::default()
        };
        r.held_out.switch_agreement = 1.0;
        r.held_out.k_agreement = 0.999;
        assert_eq!(verdict(&r), None);
        r.held_out.k_agreement = 0.99;
        r.held_out.unsafe_passes_after = 2;
        assert_eq!(
            verdict(&r).unwrap(),
            "chosen-k agreement 0.9900 < 0.9950; 2 unsafe passes after the int8 margin > 0"
        );
    }

    #[test]
    fn the_held_out_csv_names_its_columns_and_keeps_the_bits() {
        let row = HeldOutRow {
            obs: vec![0.1, -3.0e-9],
            action: vec![f32::MIN_POSITIVE],
            z_f32: -12.999_999,
            z_int8: -13.5,
            k_f32: 0.7,
            k_int8: 0.6,
            intervened_f32: true,
            intervened_int8: false,
        };
        let csv = held_out_csv(std::slice::from_ref(&row));
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some("obs0,obs1,act0,z_f32,z_int8,k_f32,k_int8,intervened_f32,intervened_int8")
        );
        let v: Vec<&str> = lines.next().unwrap().split(',').collect();
        let back: Vec<f32> = v[..7].iter().map(|x| x.parse().unwrap()).collect();
        let want = [
            0.1,
            -3.0e-9,
            f32::MIN_POSITIVE,
            -12.999_999,
            -13.5,
            0.7,
            0.6,
        ];
        for (b, w) in back.iter().zip(want) {
            assert_eq!(b.to_bits(), w.to_bits());
        }
        assert_eq!(&v[7..], ["1", "0"]);
        assert_eq!(lines.next(), None);
        assert_eq!(held_out_csv(&[]), "");
    }

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(
            (
                nearest_rank(&v, 1.0),
                nearest_rank(&v, 50.0),
                nearest_rank(&v, 99.0)
            ),
            (1.0, 50.0, 99.0)
        );
        assert_eq!(nearest_rank::<f64>(&[], 50.0), 0.0);
    }
}
