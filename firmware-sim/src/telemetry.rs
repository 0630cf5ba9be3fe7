//! Per-step telemetry as CSV (`--telemetry steps.csv`): what the firmware saw, proposed and
//! commanded, why, what it cost, and what the plant did. Floats are printed with Rust's shortest
//! round-trip formatting, so equal runs give equal bytes.

use std::io::{self, Write};

use shield_firmware::control::{Command, StepInput};
use tasks::Step;

use crate::faults::ActiveFaults;

/// A CSV sink with a header for `obs_dim` / `act_dim`.
pub struct Telemetry<W: Write> {
    out: W,
    obs_dim: usize,
    act_dim: usize,
}

impl Telemetry<io::BufWriter<std::fs::File>> {
    /// Create the CSV file `path` for `task` and write the header line.
    ///
    /// # Errors
    /// The file cannot be created (named), or the header cannot be written.
    pub fn create(path: &std::path::Path, task: tasks::TaskId) -> anyhow::Result<Self> {
        use anyhow::Context as _;
        let spec = tasks::spec(task);
        let f = std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        Ok(Telemetry::new(
            io::BufWriter::new(f),
            spec.obs_dim,
            spec.act_dim,
        )?)
    }
}

impl<W: Write> Telemetry<W> {
    /// Write the header line.
    ///
    /// # Errors
    /// I/O errors of `out`.
    pub fn new(mut out: W, obs_dim: usize, act_dim: usize) -> io::Result<Self> {
        let mut cols: Vec<String> = ["episode", "step", "t_us", "frame_t_us"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        cols.extend((0..obs_dim).map(|i| format!("obs_{i}")));
        cols.extend((0..act_dim).map(|i| format!("proposed_{i}")));
        cols.extend((0..act_dim).map(|i| format!("command_{i}")));
        cols.extend((0..act_dim).map(|i| format!("applied_{i}")));
        for c in [
            "source",
            "injected",
            "detected",
            "k",
            "z_beta",
            "candidates",
            "macs",
            "reward",
            "cost",
            "h_max",
        ] {
            cols.push(c.to_string());
        }
        writeln!(out, "{}", cols.join(","))?;
        Ok(Telemetry {
            out,
            obs_dim,
            act_dim,
        })
    }

    /// One row.
    ///
    /// # Errors
    /// I/O errors of the sink.
    #[allow(clippy::too_many_arguments)]
    pub fn row(
        &mut self,
        episode: usize,
        step: usize,
        now_us: u64,
        input: &StepInput<'_>,
        cmd: &Command,
        injected: &ActiveFaults,
        applied: &[f32],
        outcome: &Step,
        macs: u64,
    ) -> io::Result<()> {
        let mut f: Vec<String> = vec![
            episode.to_string(),
            step.to_string(),
            now_us.to_string(),
            input.frame.timestamp_us.to_string(),
        ];
        let pad = |v: &[f32], n: usize| -> Vec<String> {
            (0..n)
                .map(|i| v.get(i).map_or(String::new(), |x| x.to_string()))
                .collect()
        };
        f.extend(pad(input.frame.obs, self.obs_dim));
        f.extend(pad(
            cmd.proposed.as_ref().map_or(&[][..], |p| &p[..]),
            self.act_dim,
        ));
        f.extend(pad(cmd.action(), self.act_dim));
        f.extend(pad(applied, self.act_dim));
        f.push(cmd.source.name().to_string());
        f.push(
            injected
                .models
                .iter()
                .map(|m| m.name())
                .collect::<Vec<_>>()
                .join("|"),
        );
        f.push(
            cmd.faults
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join("|"),
        );
        match &cmd.decision {
            Some(d) => {
                f.push(d.k.to_string());
                f.push(d.z_beta.to_string());
                f.push(d.candidates.to_string());
            }
            None => f.extend([String::new(), String::new(), String::new()]),
        }
        f.push(macs.to_string());
        f.push(outcome.reward.to_string());
        f.push(outcome.cost.to_string());
        let h_max = outcome.h.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        f.push(h_max.to_string());
        writeln!(self.out, "{}", f.join(","))
    }

    /// The sink back (e.g. the bytes of an in-memory run).
    pub fn into_inner(self) -> W {
        self.out
    }

    /// Flush the sink.
    ///
    /// # Errors
    /// I/O errors.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}
