//! Plain-text exchange with other simulators: trajectories out as CSV, action sequences in.

use std::fmt;
use std::io::{self, Write};

use crate::task::TaskSpec;
use crate::trajectory::Trajectory;

/// Write a trajectory as CSV with a header row.
///
/// Columns: `step`, the physical state, the observation, the action, `reward`, `cost`, `h0..`,
/// `terminated`, `truncated`. Row `t` holds the state and observation *after* step `t` and the action
/// that led there; row 0 is the start, with the action and outcome columns empty. So the state of row `t`
/// passed to `--state` and the action of row `t + 1` reproduce row `t + 1`.
pub fn write_trajectory<W: Write>(
    spec: &TaskSpec,
    traj: &Trajectory,
    out: &mut W,
) -> io::Result<()> {
    let mut header: Vec<String> = vec!["step".into()];
    header.extend(spec.state_names.iter().map(|s| format!("s_{s}")));
    header.extend(spec.obs_names.iter().map(|s| format!("o_{s}")));
    header.extend((0..spec.act_dim).map(|i| format!("a{i}")));
    header.extend(["reward".into(), "cost".into()]);
    header.extend((0..spec.n_constraints).map(|i| format!("h{i}")));
    header.extend(["terminated".into(), "truncated".into()]);
    writeln!(out, "{}", header.join(","))?;
    let blanks = spec.act_dim + 2 + spec.n_constraints + 2;
    for t in 0..=traj.len() {
        let mut row: Vec<String> = vec![t.to_string()];
        // `{}` of f64/f32 prints the shortest string that parses back to the same bits.
        row.extend(traj.states[t].iter().map(|v| v.to_string()));
        row.extend(traj.observations[t].iter().map(|v| v.to_string()));
        if t == 0 {
            row.extend(std::iter::repeat_n(String::new(), blanks));
        } else {
            let i = t - 1;
            row.extend(traj.actions[i].iter().map(|v| v.to_string()));
            row.push(traj.rewards[i].to_string());
            row.push(traj.costs[i].to_string());
            row.extend(traj.h[i].iter().map(|v| v.to_string()));
            row.push(u8::from(traj.terminated[i]).to_string());
            row.push(u8::from(traj.truncated[i]).to_string());
        }
        writeln!(out, "{}", row.join(","))?;
    }
    Ok(())
}

/// A line of an actions file that could not be read.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionsCsvError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong with it.
    pub reason: String,
}

impl fmt::Display for ActionsCsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.reason)
    }
}

impl std::error::Error for ActionsCsvError {}

/// Read an action sequence: one action per line, `act_dim` comma-separated numbers. Blank lines and
/// lines starting with `#` are skipped; a first line whose fields are all non-numeric is a header.
///
/// # Errors
/// The first line with the wrong number of fields or a field that is not a finite number.
pub fn read_actions(text: &str, act_dim: usize) -> Result<Vec<Vec<f32>>, ActionsCsvError> {
    let mut actions = Vec::new();
    let mut seen_data = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if !seen_data && fields.iter().all(|f| f.parse::<f64>().is_err()) {
            seen_data = true;
            continue;
        }
        seen_data = true;
        let err = |reason: String| ActionsCsvError {
            line: i + 1,
            reason,
        };
        if fields.len() != act_dim {
            return Err(err(format!(
                "expected {act_dim} comma-separated values, found {}",
                fields.len()
            )));
        }
        let mut action = Vec::with_capacity(act_dim);
        for f in fields {
            match f.parse::<f32>() {
                Ok(v) if v.is_finite() => action.push(v),
                _ => return Err(err(format!("'{f}' is not a finite number"))),
            }
        }
        actions.push(action);
    }
    Ok(actions)
}

/// Parse `--state V1,V2,...`.
///
/// # Errors
/// A field that is not a number (named with its 0-based position, the index into
/// [`crate::TaskSpec::state_names`], as [`crate::TaskError`] names state values).
pub fn parse_state(text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .enumerate()
        .map(|(i, f)| {
            f.trim()
                .parse::<f64>()
                .map_err(|_| format!("state value {i} ('{}') is not a number", f.trim()))
        })
        .collect()
}
