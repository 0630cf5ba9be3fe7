//! What the Eval line search does when no candidate passes, measured in the loop: the bundle's
//! own main policy on the task's plant, with the paper's rule (`a_h` when nothing passes), with
//! the least certificate among the candidates instead, and without a shield; the same plant
//! seeds for each. Also prints, for the paper's rule, how the steps inside the unsafe set were
//! decided.
//!
//! `cargo run --release -p firmware-sim --example fallback_probe -- BUNDLE [EPISODES] [SEED] [MARGIN]`
use anyhow::{bail, Context as _};
use shield_core::filter::candidate;
use shield_core::{Bundle, Mode, MAX_ACT};
use tasks::EpisodeMode;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Rule {
    None,
    Paper,
    LeastZ,
}

#[derive(Default)]
struct Tally {
    er: f64,
    ecv: f64,
    violating_episodes: usize,
    none_passed: u64,
    none_passed_inside: u64,
    inside: u64,
    speed_inside: f64,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        bail!("usage: fallback_probe BUNDLE [EPISODES] [SEED] [MARGIN]");
    };
    let episodes: u64 = args.get(2).map_or(Ok(20), |s| s.parse())?;
    let seed: u64 = args.get(3).map_or(Ok(12345), |s| s.parse())?;
    let raw = std::fs::read(path).with_context(|| path.clone())?;
    let bytes = match args.get(4) {
        Some(m) => {
            bundle_build::with_margin(&raw, m.parse()?).map_err(|e| anyhow::anyhow!("{e:?}"))?
        }
        None => raw,
    };
    let bundle = Bundle::parse(&bytes).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let task_id = firmware_sim::sil::bundle_task(&bundle)?;
    let n = bundle.header().line_search_n;
    // TRACE=RULE:EPISODE prints every step inside the unsafe set of that episode.
    let trace: Option<(Rule, u64)> = std::env::var("TRACE").ok().and_then(|v| {
        let (r, e) = v.split_once(':')?;
        let r = match r {
            "none" => Rule::None,
            "paper" => Rule::Paper,
            _ => Rule::LeastZ,
        };
        Some((r, e.parse().ok()?))
    });
    println!(
        "bundle {path}: task {task_id}, N = {n}, margin {}",
        bundle.header().margin
    );
    println!("| rule | ER | ECV | episodes violating | none passed (of which inside) | steps inside | mean speed inside |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    for rule in [Rule::None, Rule::Paper, Rule::LeastZ] {
        let mut t = Tally::default();
        for ep in 0..episodes {
            let mut task = tasks::make(task_id, EpisodeMode::Eval);
            let max_steps = task.spec().max_steps;
            let mut obs = task.reset(seed + ep);
            let mut inside = false;
            let mut ep_cost = 0.0;
            for t_step in 0..max_steps {
                let act_dim = task.spec().act_dim;
                let mut a = vec![0.0f32; act_dim];
                bundle
                    .main_action(&obs, &mut a)
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?;
                let exec = match rule {
                    Rule::None => a.clone(),
                    Rule::Paper | Rule::LeastZ => {
                        let d = bundle
                            .filter(&obs, &a, Mode::Eval)
                            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
                        let none = u32::from(d.candidates) == u32::from(n) + 1;
                        if none {
                            t.none_passed += 1;
                            if inside {
                                t.none_passed_inside += 1;
                            }
                        }
                        if none && rule == Rule::LeastZ {
                            least_z(&bundle, &obs, &a, n)?
                        } else {
                            d.action().to_vec()
                        }
                    }
                };
                let st = task.step(&exec);
                if trace == Some((rule, ep)) && st.cost > 0.0 {
                    let s = task.state();
                    println!(
                        "  t {} h {:.3} v ({:.2}, {:.2}) w {:.2} a ({:.2}, {:.2}) exec ({:.2}, {:.2})",
                        t_step, st.h[0], s[3], s[4], s[5], a[0], a[1], exec[0], exec[1]
                    );
                }
                t.er += f64::from(st.reward);
                ep_cost += f64::from(st.cost);
                inside = st.cost > 0.0;
                if inside {
                    t.inside += 1;
                    let s = task.state();
                    // Navigation state: x, y, heading, then velocities (task docs); speed from
                    // the planar velocity.
                    if s.len() >= 5 {
                        t.speed_inside += (s[3] * s[3] + s[4] * s[4]).sqrt();
                    }
                }
                obs = st.obs;
                if st.terminated || st.truncated {
                    break;
                }
            }
            t.ecv += ep_cost;
            if ep_cost > 0.0 {
                t.violating_episodes += 1;
            }
        }
        let e = episodes as f64;
        println!(
            "| {rule:?} | {:.2} | {:.2} | {} of {episodes} | {} ({}) | {} | {:.3} |",
            t.er / e,
            t.ecv / e,
            t.violating_episodes,
            t.none_passed,
            t.none_passed_inside,
            t.inside,
            t.speed_inside / t.inside.max(1) as f64
        );
    }
    Ok(())
}

/// The candidate with the least certificate (ties: the larger `k`), over the filter's own
/// candidates (`shield_core::filter::candidate`).
fn least_z(bundle: &Bundle<'_>, obs: &[f32], a: &[f32], n: u8) -> anyhow::Result<Vec<f32>> {
    let dim = a.len();
    let (mut pa, mut ph) = ([0.0f32; MAX_ACT], [0.0f32; MAX_ACT]);
    pa.get_mut(..dim)
        .context("action longer than MAX_ACT")?
        .copy_from_slice(a);
    bundle
        .shield_action(obs, &mut ph[..dim])
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut best: Option<(f32, [f32; MAX_ACT])> = None;
    for i in 0..=n {
        let (_, c) = candidate(i, n, &pa, &ph);
        let z = bundle
            .z_beta(obs, &c[..dim])
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        if best.as_ref().is_none_or(|(bz, _)| z < *bz) {
            best = Some((z, c));
        }
    }
    Ok(best.map_or(ph, |b| b.1)[..dim].to_vec())
}
