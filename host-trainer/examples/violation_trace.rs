//! What the certificate said before each violation of a run's final policy (issue 16's
//! diagnosis: is `Z_β` too optimistic, or does it see the danger and `π_h` fail to escape?).
//!
//! `cargo run --release -p host-trainer --example violation_trace -- RUN_DIR [EPISODES]`
//!
//! Replays the final evaluation's episodes (`final_eval`'s seed) of `RUN_DIR/bundle-f32.bin`
//! through the evaluation line search and, for every violation onset (a violating step after a
//! clean one), looks at the 20 steps before it: how many executed actions the certificate called
//! safe (`z_beta ≤ 0`), whether the line search had to fall back to `a_h` (`k = 0`), and whether
//! even `a_h` failed (`z_beta(a_h) > 0`). Prints one line per onset and a tally.

use anyhow::{anyhow, Context, Result};
use host_trainer::config::TrainConfig;
use host_trainer::experiment::task_id;
use host_trainer::final_eval::FINAL_EVAL_SEED;
use host_trainer::seeds::{Seeds, Stream};
use rand::Rng as _;
use shield_core::{Bundle, Mode};
use std::collections::VecDeque;
use tasks::EpisodeMode;

/// What one step looked like to the shield.
#[derive(Clone, Copy)]
struct Seen {
    z_exec: f32,
    z_shield: f32,
    k: f32,
    h: f32,
    a_h: [f32; 2],
    speed: f64,
    /// `z_beta(s, (c, a_h[1]))` for the forward command `c` at the low end, 0 and the high end.
    z_fwd: [f32; 3],
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let run = std::path::PathBuf::from(args.next().context("usage: violation_trace RUN_DIR")?);
    let episodes: usize = args.next().map_or(Ok(50), |s| s.parse())?;
    let cfg = TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml"))?)?;
    let bytes = std::fs::read(run.join("bundle-f32.bin"))?;
    let bundle = Bundle::parse(&bytes).map_err(|e| anyhow!("{e}"))?;
    let mut env = tasks::make(task_id(&cfg)?, EpisodeMode::Eval);
    let a_dim = usize::from(bundle.header().act_dim);
    let mut rng = Seeds::new(FINAL_EVAL_SEED).rng(Stream::Eval);
    let (mut blind, mut cornered, mut late, mut onsets) = (0, 0, 0, 0);
    // Steps between the first alarm (`z_beta(a_h) > 0`) and the onset, over the alarmed onsets.
    let mut leads: Vec<usize> = Vec::new();
    let mut a = vec![0.0f32; a_dim];
    let mut a_h = vec![0.0f32; a_dim];
    for ep in 0..episodes {
        let mut obs = env.reset(rng.random());
        let mut hist: VecDeque<Seen> = VecDeque::with_capacity(21);
        let mut was_violating = false;
        for t in 0..env.spec().max_steps {
            bundle
                .main_action(&obs, &mut a)
                .map_err(|e| anyhow!("{e}"))?;
            let d = bundle
                .filter(&obs, &a, Mode::Eval)
                .map_err(|e| anyhow!("{e}"))?;
            bundle
                .shield_action(&obs, &mut a_h)
                .map_err(|e| anyhow!("{e}"))?;
            let z_shield = bundle.z_beta(&obs, &a_h).map_err(|e| anyhow!("{e}"))?;
            let h = env
                .observed_constraint(&obs)
                .map_or(f32::NAN, |v| v.iter().copied().fold(f32::MIN, f32::max));
            let (lo, hi) = (env.spec().act_low[0], env.spec().act_high[0]);
            let mut z_fwd = [0.0f32; 3];
            for (z, c) in z_fwd.iter_mut().zip([lo, 0.0, hi]) {
                let mut probe = a_h.clone();
                probe[0] = c;
                *z = bundle.z_beta(&obs, &probe).map_err(|e| anyhow!("{e}"))?;
            }
            let st = env.state();
            let speed = if st.len() >= 5 {
                st[3].hypot(st[4])
            } else {
                f64::NAN
            };
            hist.push_back(Seen {
                z_exec: d.z_beta,
                z_shield,
                k: d.k,
                h,
                a_h: [a_h[0], a_h.get(1).copied().unwrap_or(0.0)],
                speed,
                z_fwd,
            });
            if hist.len() > 20 {
                hist.pop_front();
            }
            let step = env.step(d.action());
            let violating = step.cost > 0.0;
            if violating && !was_violating {
                onsets += 1;
                let safe_said = hist.iter().filter(|s| s.z_exec <= 0.0).count();
                let fallbacks = hist.iter().filter(|s| s.k == 0.0).count();
                let shield_failed = hist.iter().filter(|s| s.z_shield > 0.0).count();
                let first_alarm = hist.iter().position(|s| s.z_shield > 0.0);
                if let Some(p) = first_alarm {
                    leads.push(hist.len() - p);
                }
                let kind = if shield_failed == 0 {
                    blind += 1;
                    "blind: z_beta(a_h) <= 0 on all 20 steps before"
                } else if first_alarm.is_some_and(|p| p >= 15) {
                    late += 1;
                    "late: the first alarm came <= 5 steps before"
                } else {
                    cornered += 1;
                    "cornered: a_h itself failed well before"
                };
                let fw: Vec<String> = hist
                    .iter()
                    .map(|s| format!("{:.2}/{:.2}/{:.2}", s.z_fwd[0], s.z_fwd[1], s.z_fwd[2]))
                    .collect();
                let zs: Vec<String> = hist.iter().map(|s| format!("{:.2}", s.z_exec)).collect();
                let hs: Vec<String> = hist.iter().map(|s| format!("{:.2}", s.h)).collect();
                let vs: Vec<String> = hist.iter().map(|s| format!("{:.2}", s.speed)).collect();
                let ahs: Vec<String> = hist
                    .iter()
                    .map(|s| format!("{:.3}/{:.2}", s.a_h[0], s.a_h[1]))
                    .collect();
                println!(
                    "episode {ep} step {t}: {kind}; of the 20 steps: {safe_said} executed with z<=0, \
                     {fallbacks} at k=0, {shield_failed} with z(a_h)>0\n  z_exec {}\n  h      {}\n  speed  {}\n  a_h    {}\n  z(brake/0/full) {}",
                    zs.join(" "),
                    hs.join(" "),
                    vs.join(" "),
                    ahs.join(" "),
                    fw.join(" ")
                );
            }
            was_violating = violating;
            if step.terminated || step.truncated {
                break;
            }
            obs = step.obs;
        }
    }
    leads.sort_unstable();
    let median = leads.get(leads.len() / 2).copied().unwrap_or(0);
    println!(
        "{onsets} violation onsets in {episodes} episodes: {blind} blind, {late} late alarm, \
         {cornered} cornered; first alarm before the onset: median {median} steps (of 20 looked at)"
    );
    Ok(())
}
