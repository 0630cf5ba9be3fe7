//! `firmware-sim certify`: the command line around [`crate::certify`] (arguments, progress bar,
//! the files it writes, the exit code).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use shield_core::Bundle;
use tasks::TaskId;

use crate::certify::{self, CertifyConfig, Progress, DEFAULT_GRID};
use crate::certify_faults::{FaultCampaign, KINDS};
use crate::cli::OwnController;
use crate::files::{locate_bundle, read, write};

/// `certify` arguments.
#[derive(Args, Debug)]
pub struct CertifyArgs {
    /// Bundle to certify (as it would be flashed).
    #[arg(long)]
    pub bundle: PathBuf,
    /// Episodes per family and start set (half calibrate δ, half are held out; at least 2).
    #[arg(long, default_value_t = 8)]
    pub episodes: usize,
    /// Campaign seed (every episode's seed derives from it).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Cap on steps per episode (default: the task's length).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Margin grid δ, strictly increasing, comma-separated (certificate units).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub margins: Option<Vec<f32>>,
    /// Only these families, comma-separated (default: every one that applies).
    #[arg(long, value_delimiter = ',')]
    pub families: Option<Vec<String>>,
    /// Start sets, comma-separated: `start` (the task's start distribution), `stress` (its
    /// stress set). The check before flashing is both (the default).
    #[arg(long, value_delimiter = ',', default_value = "start,stress")]
    pub starts: Vec<crate::sil::Start>,
    /// Directory for certificate.json, certificate.md and worst-episode.png.
    #[arg(long, default_value = "certify-out")]
    pub out: PathBuf,
    /// When the bundle certifies, write a copy of it with δ set here (not written otherwise).
    #[arg(long, value_name = "OUT.bin")]
    pub write_margin: Option<PathBuf>,
    /// Do not draw the worst held-out episode.
    #[arg(long)]
    pub no_png: bool,
    /// Print certificate.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Skip the fault campaign (every fault kind × duration on every episode, at δ).
    #[arg(long)]
    pub no_faults: bool,
    /// Fault durations in frames, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,4,16")]
    pub fault_frames: Vec<usize>,
    /// Fault kinds, comma-separated (default: nan, inf, dropout, stuck, noise, saturate).
    #[arg(long, value_delimiter = ',')]
    pub fault_kinds: Option<Vec<String>>,
    /// Add your own controller (family `external`) or an actions file (family `actions`).
    #[command(flatten)]
    pub own: OwnController,
}

/// The progress bar on stderr (drawn only on a terminal) and one line per phase.
struct Bar(ProgressBar);

impl Progress for Bar {
    fn phase(&mut self, what: &str, episodes: u64) {
        self.0.inc_length(episodes);
        self.0.set_message(what.to_string());
        self.0
            .suspend(|| eprintln!("certify: {what} (up to {episodes} episodes)"));
    }

    fn episode(&mut self) {
        self.0.inc(1);
    }
}

/// The fault campaign the arguments ask for.
fn fault_campaign(a: &CertifyArgs) -> anyhow::Result<Option<FaultCampaign>> {
    if a.no_faults {
        return Ok(None);
    }
    if let Some(f) = a.fault_frames.iter().find(|f| **f == 0) {
        anyhow::bail!("--fault-frames {f}: a fault lasts at least one frame");
    }
    let kinds = match &a.fault_kinds {
        None => KINDS.to_vec(),
        Some(names) => names
            .iter()
            .map(|n| {
                KINDS.iter().copied().find(|k| k == n).ok_or_else(|| {
                    anyhow::anyhow!(
                        "--fault-kinds: unknown kind '{n}'; known: {}",
                        KINDS.join(", ")
                    )
                })
            })
            .collect::<anyhow::Result<_>>()?,
    };
    Ok(Some(FaultCampaign {
        kinds,
        durations: a.fault_frames.clone(),
    }))
}

/// Run `certify`.
///
/// # Errors
/// Tool failures: I/O, bad arguments, a controller process that exits.
pub fn certify(a: &CertifyArgs) -> anyhow::Result<ExitCode> {
    let path = locate_bundle(&a.bundle)?;
    let bytes = read(&path)?;
    let task: TaskId = match Bundle::parse(&bytes) {
        Ok(b) => {
            crate::sil::bundle_task(&b).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        }
        Err(e) => {
            eprintln!("firmware-sim: {}: not a bundle: {e}", path.display());
            return Ok(ExitCode::from(1));
        }
    };
    let cfg = CertifyConfig {
        episodes: a.episodes,
        seed: a.seed,
        max_steps: a.max_steps,
        grid: a.margins.clone().unwrap_or_else(|| DEFAULT_GRID.to_vec()),
        only: a.families.clone(),
        starts: a.starts.clone(),
        external: a.own.external()?,
        actions: a.own.actions_file(tasks::spec(task).act_dim)?,
        faults: fault_campaign(a)?,
    };
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("[{bar:30}] {pos}/{len} episodes  {msg}  ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut progress = Bar(bar);
    let started = std::time::Instant::now();
    let cert = certify::certify(&bytes, &cfg, &mut progress)
        .with_context(|| format!("certify {}", path.display()))?;
    progress.0.finish_and_clear();
    let elapsed = started.elapsed();

    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create", a.out.display()))?;
    let name = path.display().to_string();
    let picture = match (a.no_png, cert.worst_held_out()) {
        (false, Some(e)) => {
            let (with, without) = certify::replay(&bytes, &cfg, &cert, e)?;
            let png = a.out.join("worst-episode.png");
            let what = format!(
                "{} from {}",
                cert.families.get(e.family).map_or("?", |s| s.as_str()),
                e.start.name()
            );
            let label = format!("{what}, shield δ = {}", cert.evaluated_margin);
            let plain = format!("{what}, no shield");
            crate::picture::render(task, &[(&label, &with), (&plain, &without)], &png)?;
            Some("worst-episode.png")
        }
        _ => None,
    };
    let json = cert.to_json(&name, picture);
    write(
        &a.out.join("certificate.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    write(
        &a.out.join("certificate.md"),
        cert.markdown(&name, picture).as_bytes(),
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        println!(
            "{task}, bundle {name} (CRC {:#010x}), {} episodes per family and start set, held out at δ = {}:\n",
            cert.bundle_crc, cert.episodes_per_set, cert.evaluated_margin
        );
        print!("{}", cert.table(certify::Half::HeldOut));
        for why in &cert.skipped {
            println!("skipped {why}");
        }
        if let Some(t) = cert.fault_table() {
            print!("\n{t}");
        }
        println!("\n{}", cert.verdict());
        if let Some(v) = cert.fault_verdict() {
            println!("{v}");
        }
    }
    eprintln!(
        "certify: {} episodes in {:.1} s; wrote {}/certificate.json, certificate.md{}",
        cert.episodes.len(),
        elapsed.as_secs_f64(),
        a.out.display(),
        if picture.is_some() {
            ", worst-episode.png"
        } else {
            ""
        }
    );
    if let Some(out) = &a.write_margin {
        match cert.margin.filter(|_| cert.certified()) {
            Some(m) => {
                let with = bundle_build::with_margin(&bytes, m)?;
                let crc = Bundle::parse(&with)
                    .map_err(|e| anyhow::anyhow!("{e}"))?
                    .crc();
                write(out, &with)?;
                eprintln!(
                    "wrote {}: the bundle with margin δ = {m} (CRC {crc:#010x})",
                    out.display()
                );
            }
            None => eprintln!(
                "--write-margin: {} not written: the bundle did not certify",
                out.display()
            ),
        }
    }
    Ok(if cert.certified() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
