//! Open-loop actions from a file (`--actions FILE.csv`): line `t` of the file is the proposed
//! action of control step `t` of every episode.
//!
//! Format: one action per line, `act_dim` comma-separated finite numbers (spaces around them
//! allowed). A first line in which no field is a number is a header and skipped (so
//! `force` or `left,right` may head the file); blank lines at the end are ignored, anywhere else
//! they are errors. Values outside the action bounds are allowed: the shield clips a proposal to
//! the bounds before it certifies it, and the actuator clips what it applies. Every other line is
//! checked when the file is loaded, and the first bad one is an error naming its line number.
//!
//! Past the file's last line the episode ends (the step is not run); each episode replays the
//! file from its first action. The proposal does not depend on the observation, so a NaN frame
//! the firmware refuses does not shift later actions: step `t` always proposes line `t`.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use shield_firmware::control::Controller;
use tasks::TaskSpec;

use crate::controllers::{ControllerFactory, Flow, HostController};

/// A loaded actions file.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionsFile {
    /// Where it came from.
    pub path: PathBuf,
    /// One action per control step.
    pub rows: Vec<Vec<f32>>,
}

/// Parse the text of an actions file for actions of `act_dim` components.
///
/// # Errors
/// `line N: ...` for the first bad line (1-based, counting the header), or a file with no action.
pub fn parse(text: &str, act_dim: usize) -> Result<Vec<Vec<f32>>, String> {
    let lines: Vec<&str> = text.lines().collect();
    let last = lines
        .iter()
        .rposition(|l| !l.trim().is_empty())
        .map_or(0, |i| i + 1);
    let mut rows = Vec::new();
    for (i, line) in lines.iter().take(last).enumerate() {
        let n = i + 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if i == 0 && !fields.iter().any(|f| f.parse::<f32>().is_ok()) && !line.trim().is_empty() {
            continue; // header
        }
        if line.trim().is_empty() {
            return Err(format!("line {n}: empty line (one action per line)"));
        }
        if fields.len() != act_dim {
            return Err(format!(
                "line {n}: {} values, the task's action has {act_dim} ('{}')",
                fields.len(),
                line.trim()
            ));
        }
        let mut row = Vec::with_capacity(act_dim);
        for (j, f) in fields.iter().enumerate() {
            let v: f32 = f
                .parse()
                .map_err(|_| format!("line {n}: value {} '{f}' is not a number", j + 1))?;
            if !v.is_finite() {
                return Err(format!("line {n}: value {} '{f}' is not finite", j + 1));
            }
            row.push(v);
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err("no action in the file".into());
    }
    Ok(rows)
}

impl ActionsFile {
    /// Read and check `path` for actions of `act_dim` components.
    ///
    /// # Errors
    /// An unreadable file, or a bad line (the message names the file and the line).
    pub fn load(path: &Path, act_dim: usize) -> anyhow::Result<ActionsFile> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        let rows = parse(&text, act_dim).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(ActionsFile {
            path: path.to_path_buf(),
            rows,
        })
    }
}

/// The open-loop controller and its own factory (no per-episode state but the step index).
pub struct OpenLoop {
    file: ActionsFile,
    t: usize,
}

impl OpenLoop {
    /// Replay `file` in every episode.
    pub fn new(file: ActionsFile) -> Self {
        OpenLoop { file, t: 0 }
    }
}

impl Controller for OpenLoop {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        match self.file.rows.get(self.t) {
            Some(row) => {
                for (o, v) in out.iter_mut().zip(row) {
                    *o = *v;
                }
            }
            None => out.fill(f32::NAN), // not reached: begin_step ends the episode first
        }
    }
}

impl HostController for OpenLoop {
    fn controller(&mut self) -> &mut dyn Controller {
        self
    }

    fn begin_step(&mut self, t: usize) -> Flow {
        self.t = t;
        if t < self.file.rows.len() {
            Flow::Continue
        } else {
            Flow::EndEpisode
        }
    }
}

impl ControllerFactory for OpenLoop {
    fn name(&self) -> String {
        format!("actions '{}'", self.file.path.display())
    }

    fn episode(
        &mut self,
        _spec: &TaskSpec,
        _seed: u64,
    ) -> anyhow::Result<&mut (dyn HostController + '_)> {
        self.t = 0;
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_is_skipped_and_trailing_blank_lines_ignored() {
        assert_eq!(
            parse("left,right\n0.5, -1\n 1e-3 ,2\n\n  \n", 2).unwrap(),
            vec![vec![0.5, -1.0], vec![0.001, 2.0]]
        );
        assert_eq!(parse("0.25\n-1", 1).unwrap(), vec![vec![0.25], vec![-1.0]]);
    }

    #[test]
    fn bad_lines_are_errors_naming_the_line() {
        let cases = [
            (
                "force\n0.1\nabc\n",
                1,
                "line 3: value 1 'abc' is not a number",
            ),
            (
                "0.1\n0.2,0.3\n",
                1,
                "line 2: 2 values, the task's action has 1 ('0.2,0.3')",
            ),
            (
                "0.1\n\n0.2\n",
                1,
                "line 2: empty line (one action per line)",
            ),
            ("0.1,nan\n", 2, "line 1: value 2 'nan' is not finite"),
            ("0.1,1e39\n", 2, "line 1: value 2 '1e39' is not finite"),
            ("a,b\nc,d\n", 2, "line 2: value 1 'c' is not a number"),
            ("header\n\n", 1, "no action in the file"),
            ("", 1, "no action in the file"),
        ];
        for (text, dim, want) in cases {
            assert_eq!(parse(text, dim).unwrap_err(), want, "{text:?}");
        }
    }

    #[test]
    fn the_episode_ends_past_the_last_line_and_each_episode_replays_it() {
        let mut c = OpenLoop::new(ActionsFile {
            path: "a.csv".into(),
            rows: vec![vec![0.5], vec![-0.5]],
        });
        let spec = tasks::spec(tasks::TaskId::CartpoleMove);
        for _ in 0..2 {
            let h = c.episode(&spec, 0).unwrap();
            let mut out = [0.0f32];
            for (t, want) in [0.5f32, -0.5].into_iter().enumerate() {
                assert_eq!(h.begin_step(t), Flow::Continue);
                h.controller().act(&[0.0; 4], &mut out);
                assert_eq!(out, [want]);
            }
            assert_eq!(h.begin_step(2), Flow::EndEpisode);
        }
    }
}
