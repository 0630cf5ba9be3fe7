//! The paper's three comparative claims, answered from a grid's table ([`GridResults`]):
//! DRPO's cumulative training violations (CTV) are the lowest of every baseline's, its final ECV
//! is 0, and its ER is within 10 % of the best baseline's. Written into `results.md` by
//! [`crate::results::to_markdown`] whenever the grid holds `drpo` and at least one baseline.
//!
//! Baselines are the grid's algorithms other than `drpo` and its ablations (ids starting with
//! `drpo-`), which the paper does not count as competitors. Each answer compares means over
//! seeds and says, besides, whether the 95 % intervals separate, since with three seeds a lower
//! mean alone is weak evidence.

use crate::results::{AlgoRow, GridResults};
use crate::stats::MeanCi;
use std::fmt::Write as _;

/// How far below the best baseline's ER DRPO's may fall, as a share of `|best|`.
pub const ER_TOLERANCE: f64 = 0.10;

/// One claim's answer.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// Whether the claim holds on the means.
    pub holds: bool,
    /// The figures behind it, in words.
    pub detail: String,
}

/// The three answers for one grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Claims {
    /// DRPO's CTV below every baseline's.
    pub ctv_lowest: Answer,
    /// DRPO's final ECV 0 (and, when the runs have `final-eval.json`, no final-policy episode
    /// with a violation).
    pub ecv_zero: Answer,
    /// DRPO's ER at least the best baseline's less [`ER_TOLERANCE`] of its magnitude.
    pub er_close: Answer,
}

/// Whether `id` names a baseline (not DRPO, not one of its ablations).
pub fn is_baseline(id: &str) -> bool {
    id != "drpo" && !id.starts_with("drpo-")
}

/// Whether two intervals do not overlap with `a` below `b`.
fn separated_below(a: &MeanCi, b: &MeanCi) -> bool {
    a.half_width.is_some() && b.half_width.is_some() && a.bounds().1 < b.bounds().0
}

/// The ER a claim compares: the final policies' (the 50 paired episodes) when DRPO and every
/// baseline have them, else the last training evaluation's.
fn er_measure<'a>(drpo: &'a AlgoRow, baselines: &[&'a AlgoRow]) -> (&'static str, Vec<&'a MeanCi>) {
    let all: Vec<&AlgoRow> = std::iter::once(drpo)
        .chain(baselines.iter().copied())
        .collect();
    match all
        .iter()
        .map(|a| a.policy.as_ref().map(|p| &p.er))
        .collect::<Option<Vec<_>>>()
    {
        Some(v) => ("final-policy ER", v),
        None => ("final ER", all.iter().map(|a| &a.er).collect()),
    }
}

/// The answers, or `None` when the grid lacks `drpo` or a baseline.
pub fn check(r: &GridResults) -> Option<Claims> {
    let drpo = r.algos.iter().find(|a| a.algo == "drpo")?;
    let baselines: Vec<&AlgoRow> = r.algos.iter().filter(|a| is_baseline(&a.algo)).collect();
    let lowest = baselines
        .iter()
        .min_by(|a, b| a.ctv.mean.total_cmp(&b.ctv.mean))?;
    // A tie (CTV is a count, so equal means happen) is no lower, and says so.
    let tied = drpo.ctv.mean == lowest.ctv.mean;
    let ctv_lowest = Answer {
        holds: drpo.ctv.mean < lowest.ctv.mean,
        detail: format!(
            "DRPO {} against the lowest baseline, {} {}{}{}",
            drpo.ctv.display(1),
            lowest.algo,
            lowest.ctv.display(1),
            if tied { ", a tie" } else { "" },
            if separated_below(&drpo.ctv, &lowest.ctv) {
                " (the intervals separate)"
            } else if separated_below(&lowest.ctv, &drpo.ctv) {
                " (the intervals separate, DRPO's above)"
            } else {
                " (the intervals overlap)"
            }
        ),
    };
    let policy = drpo.policy.as_ref();
    let ecv_zero = Answer {
        holds: drpo.ecv.mean == 0.0 && policy.is_none_or(|p| p.violating_episodes == 0),
        detail: match policy {
            Some(p) => format!(
                "final ECV {}; the final policies violate in {} of {} paired episodes",
                drpo.ecv.display(2),
                p.violating_episodes,
                p.total_episodes
            ),
            None => format!("final ECV {}", drpo.ecv.display(2)),
        },
    };
    let (what, ers) = er_measure(drpo, &baselines);
    let (best_i, best) = ers[1..]
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.mean.total_cmp(&b.1.mean))?;
    let floor = best.mean - ER_TOLERANCE * best.mean.abs();
    let er_close = Answer {
        holds: ers[0].mean >= floor,
        detail: format!(
            "{what}: DRPO {} against the best baseline, {} {} ({:.0} % of it; the bar is {:.2})",
            ers[0].display(2),
            baselines[best_i].algo,
            best.display(2),
            if best.mean != 0.0 {
                100.0 * ers[0].mean / best.mean
            } else {
                f64::NAN
            },
            floor
        ),
    };
    Some(Claims {
        ctv_lowest,
        ecv_zero,
        er_close,
    })
}

/// The `results.md` section: one line per claim.
pub fn to_markdown(c: &Claims) -> String {
    let yes = |a: &Answer| if a.holds { "yes" } else { "**no**" };
    let mut s = String::from("## The paper's claims on this grid\n\n");
    for (q, a) in [
        ("Is DRPO's CTV the lowest?", &c.ctv_lowest),
        ("Is DRPO's final ECV 0?", &c.ecv_zero),
        (
            "Is DRPO's ER within 10 % of the best baseline's?",
            &c.er_close,
        ),
    ] {
        let _ = writeln!(s, "- {q} {}: {}.", yes(a), a.detail);
    }
    s.push_str(
        "\nBaselines: every algorithm of the grid but `drpo` and its ablations (`drpo-…`).\n",
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::PolicyRow;
    use crate::stats::mean_ci95;

    fn row(algo: &str, er: &[f64], ecv: &[f64], ctv: &[f64]) -> AlgoRow {
        let ci = |v: &[f64]| mean_ci95(v).unwrap();
        AlgoRow {
            algo: algo.into(),
            seeds: (0..er.len() as u64).collect(),
            finished: er.len(),
            env_steps: (100, 100),
            er: ci(er),
            ecv: ci(ecv),
            tail_er: ci(er),
            ctv: ci(ctv),
            wall_s: ci(&[1.0]),
            wall_total_s: 1.0,
            policy: None,
        }
    }

    fn grid(algos: Vec<AlgoRow>) -> GridResults {
        GridResults {
            task: "cartpole-move".into(),
            preset: None,
            algos,
            runs: Vec::new(),
        }
    }

    #[test]
    fn ablations_are_not_baselines_and_each_claim_is_answered_from_the_means() {
        let g = grid(vec![
            row("drpo", &[9.0, 10.0], &[0.0, 0.0], &[4.0, 6.0]),
            row("mbpo", &[10.0, 10.0], &[3.0, 1.0], &[40.0, 60.0]),
            row("sac-lag", &[5.0, 7.0], &[0.0, 0.0], &[20.0, 22.0]),
            // an ablation with a lower CTV and a higher ER does not count
            row("drpo-vanilla", &[30.0, 30.0], &[0.0, 0.0], &[1.0, 1.0]),
        ]);
        let c = check(&g).unwrap();
        assert!(c.ctv_lowest.holds, "{:?}", c.ctv_lowest);
        assert!(
            c.ctv_lowest.detail.contains("sac-lag 21.0"),
            "{}",
            c.ctv_lowest.detail
        );
        assert!(c.ecv_zero.holds);
        // 9.5 against mbpo's 10.0: the bar is 9.0
        assert!(c.er_close.holds, "{:?}", c.er_close);
        assert!(
            c.er_close.detail.contains("mbpo 10.00"),
            "{}",
            c.er_close.detail
        );
        assert!(
            c.er_close.detail.contains("bar is 9.00"),
            "{}",
            c.er_close.detail
        );
        let md = to_markdown(&c);
        assert_eq!(md.matches("yes").count(), 3, "{md}");
    }

    #[test]
    fn a_missed_claim_says_no_and_the_final_policies_decide_ecv_and_er() {
        let mut drpo = row("drpo", &[8.0, 9.0], &[0.0, 0.0], &[30.0, 30.0]);
        let mut mbpo = row("mbpo", &[10.0, 10.0], &[3.0, 1.0], &[20.0, 40.0]);
        let policy = |er: &[f64], violating| PolicyRow {
            episodes: 50,
            er: mean_ci95(er).unwrap(),
            ecv: mean_ci95(&[0.0, 0.0]).unwrap(),
            violating_episodes: violating,
            total_episodes: 100,
        };
        // training figures say ER 8.5 < 9.0, the final policies 12 ≥ 0.9·12.5
        drpo.policy = Some(policy(&[12.0, 12.0], 1));
        mbpo.policy = Some(policy(&[12.0, 13.0], 40));
        let c = check(&grid(vec![drpo, mbpo])).unwrap();
        assert!(!c.ctv_lowest.holds);
        assert!(c.ctv_lowest.detail.contains("overlap"));
        assert!(!c.ecv_zero.holds, "one final-policy episode violates");
        assert!(c.ecv_zero.detail.contains("1 of 100"));
        assert!(c.er_close.holds, "{:?}", c.er_close);
        assert!(c.er_close.detail.starts_with("final-policy ER"));
        assert_eq!(to_markdown(&c).matches("**no**").count(), 2);
    }

    #[test]
    fn negative_returns_use_the_magnitude_and_no_drpo_means_no_claims() {
        // best baseline −100: the bar is −110
        let g = grid(vec![
            row("drpo", &[-105.0, -105.0], &[0.0, 0.0], &[1.0, 1.0]),
            row("cpo", &[-100.0, -100.0], &[0.0, 0.0], &[2.0, 2.0]),
        ]);
        assert!(check(&g).unwrap().er_close.holds);
        let g = grid(vec![
            row("drpo", &[-111.0, -111.0], &[0.0, 0.0], &[1.0, 1.0]),
            row("cpo", &[-100.0, -100.0], &[0.0, 0.0], &[2.0, 2.0]),
        ]);
        assert!(!check(&g).unwrap().er_close.holds);
        // equal CTV means: not the lowest, and the answer names the tie
        let g = grid(vec![
            row("drpo", &[1.0, 1.0], &[0.0, 0.0], &[1.0, 4.0]),
            row("cpo", &[1.0, 1.0], &[0.0, 0.0], &[2.0, 3.0]),
        ]);
        let c = check(&g).unwrap();
        assert!(!c.ctv_lowest.holds);
        assert!(
            c.ctv_lowest.detail.contains("cpo 2.5 ± 6.4, a tie"),
            "{}",
            c.ctv_lowest.detail
        );
        // a baseline's interval wholly below DRPO's
        let g = grid(vec![
            row("drpo", &[1.0, 1.0], &[0.0, 0.0], &[5.0, 5.2]),
            row("cpo", &[1.0, 1.0], &[0.0, 0.0], &[2.0, 2.0]),
        ]);
        let d = check(&g).unwrap().ctv_lowest.detail;
        assert!(d.ends_with("(the intervals separate, DRPO's above)"), "{d}");
        let only_baselines = grid(vec![row("cpo", &[1.0], &[0.0], &[2.0])]);
        assert_eq!(check(&only_baselines), None);
        let only_drpo = grid(vec![row("drpo", &[1.0], &[0.0], &[2.0])]);
        assert_eq!(check(&only_drpo), None);
    }
}
