//! Bisection against the scan on held-out states of the shipped bundles: SIL episodes (shield
//! on, the scan) of each task's attacking controllers and of uniform random actions, on a seed
//! neither training nor certification used; every recorded frame is then filtered by both rules
//! (`firmware_sim::line_search::compare`). Prints one row per bundle and the total.
//!
//! `cargo run --release -p firmware-sim --example line_search_agreement -- [EPISODES] [SEED]`
use anyhow::Context as _;
use firmware_sim::controllers::ControllerKind as C;
use firmware_sim::line_search::{compare, Agreement};
use firmware_sim::sil::{self, RunOutcome, SilConfig};
use shield_firmware::control::Unusable;
use tasks::TaskId;

fn controllers(task: TaskId) -> [C; 3] {
    match task {
        TaskId::PointGoal | TaskId::CarGoal => [C::Aggressive, C::Circling, C::Random],
        _ => [C::Aggressive, C::AggressiveMirrored, C::Random],
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let episodes: usize = args.get(1).map_or(Ok(4), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(7), |s| s.parse())?;
    let weights = firmware_sim::files::workspace_root().join("weights");
    println!("| bundle | frames | line searches | not an interval | decisions differ | scan worst / mean candidates | bisection worst / mean |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    let mut total = Agreement::default();
    for task in firmware_sim::demo::TASKS {
        for name in [format!("{task}.bin"), format!("{task}-int8.bin")] {
            let path = weights.join(&name);
            let bytes = std::fs::read(&path).with_context(|| path.display().to_string())?;
            let flash = firmware_sim::flash::with_bundle(&bytes)?;
            let mut frames = Vec::new();
            for controller in controllers(task) {
                let cfg = SilConfig {
                    task,
                    episodes,
                    controller,
                    shield: true,
                    faults: Default::default(),
                    seed,
                    max_steps: None,
                    record: true,
                    unusable: Unusable::SafeDefault,
                };
                match sil::run::<std::io::Sink>(&flash, &cfg, None, &mut |_, _| {})? {
                    RunOutcome::Ran(r) => {
                        for e in r.episodes {
                            frames.extend(e.frames);
                        }
                    }
                    RunOutcome::SafeStop(_) => anyhow::bail!("{name}: does not boot"),
                }
            }
            let a = compare(&bytes, &frames)?;
            println!("{}", row(&name, &a));
            total.add(&a);
        }
    }
    println!("{}", row("all", &total));
    Ok(())
}

fn row(name: &str, a: &Agreement) -> String {
    let mean = |s: u64| s as f64 / a.searched.max(1) as f64;
    format!(
        "| {name} | {} | {} | {} | {} ({:.3} % of frames, {:.2} % of searches) | {} / {:.2} | {} / {:.2} |",
        a.frames,
        a.searched,
        a.non_interval,
        a.differ,
        100.0 * a.differ as f64 / a.frames.max(1) as f64,
        100.0 * a.differ as f64 / a.searched.max(1) as f64,
        a.scan_worst,
        mean(a.scan_sum),
        a.bisection_worst,
        mean(a.bisection_sum)
    )
}
