//! Fault injection: the `--faults` specification and the sensor / actuator / flash fault models.
//!
//! Syntax: a comma-separated list of `KIND[:KEY=VALUE]...[@WHEN]`.
//!
//! | kind       | what it does                                                       | keys (default)           |
//! |------------|--------------------------------------------------------------------|--------------------------|
//! | `nan`      | sensor component reads NaN                                         | `obs=I` (0)              |
//! | `inf`      | sensor component reads +Inf                                        | `obs=I` (0)              |
//! | `dropout`  | no new frame: the firmware keeps getting the last one (stale)      |                          |
//! | `stuck`    | the sensor repeats the value it had when the fault began           |                          |
//! | `noise`    | Gaussian noise on every component (a burst)                        | `sigma=S` (1.0)          |
//! | `saturate` | the actuator clips commands to `±limit` of the half-range          | `limit=L` (0.2)          |
//! | `flip`     | flip bits in the flash image before boot                           | `bits=N` (1), `slot=a|b` (the booting one) |
//!
//! `WHEN` (steps of each episode, from 0): `@S..E` (S inclusive, E exclusive), `@S` (one step),
//! `@S..` (from S on), or `@p=P` (each step independently with probability P, from the run's
//! seeded generator). Without `@` the fault is active every step. `flip` ignores `WHEN`.
//!
//! Example: `nan@50..60,dropout@100..110,stuck@200..215,noise:sigma=0.5@300..320,saturate@400..420,flip:bits=2`.

use std::fmt;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use shield_firmware::boot::Slot;

/// One fault kind with its parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultModel {
    /// Observation component `obs` reads NaN.
    Nan {
        /// Component index.
        obs: usize,
    },
    /// Observation component `obs` reads +Inf.
    Inf {
        /// Component index.
        obs: usize,
    },
    /// No new sensor frame.
    Dropout,
    /// The sensor repeats its value from the first faulty step.
    Stuck,
    /// Additive Gaussian noise with standard deviation `sigma`.
    Noise {
        /// Standard deviation, in observation units.
        sigma: f32,
    },
    /// Actuator output clipped to `mid ± limit·half_range`.
    Saturate {
        /// Fraction of the half-range still available.
        limit: f32,
    },
    /// Bit flips in the flash image before boot.
    Flip {
        /// How many bits.
        bits: usize,
        /// Which slot (`None`: the one that would boot).
        slot: Option<Slot>,
    },
}

impl FaultModel {
    /// The spec name of the kind.
    pub fn name(&self) -> &'static str {
        match self {
            FaultModel::Nan { .. } => "nan",
            FaultModel::Inf { .. } => "inf",
            FaultModel::Dropout => "dropout",
            FaultModel::Stuck => "stuck",
            FaultModel::Noise { .. } => "noise",
            FaultModel::Saturate { .. } => "saturate",
            FaultModel::Flip { .. } => "flip",
        }
    }
}

/// When a fault is active.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum When {
    /// Every step.
    Always,
    /// Steps `start..end` (`end = None`: to the end of the episode).
    Window {
        /// First active step.
        start: usize,
        /// First inactive step after the window.
        end: Option<usize>,
    },
    /// Each step with probability `p`.
    Random {
        /// Probability per step.
        p: f64,
    },
}

/// One entry of the spec.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fault {
    /// What.
    pub model: FaultModel,
    /// When.
    pub when: When,
}

/// A parsed `--faults` specification.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultSpec {
    /// The entries, in spec order.
    pub faults: Vec<Fault>,
}

/// A spec that did not parse; the message says what was expected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultSpecError {
    /// The offending entry.
    pub entry: String,
    /// What is wrong with it.
    pub reason: String,
}

impl fmt::Display for FaultSpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "fault '{}': {}", self.entry, self.reason)
    }
}

impl std::error::Error for FaultSpecError {}

const KINDS: &str = "nan, inf, dropout, stuck, noise, saturate, flip";

impl std::str::FromStr for FaultSpec {
    type Err = FaultSpecError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let faults = s
            .split(',')
            .map(str::trim)
            .filter(|e| !e.is_empty())
            .map(parse_entry)
            .collect::<Result<_, _>>()?;
        Ok(FaultSpec { faults })
    }
}

fn parse_entry(entry: &str) -> Result<Fault, FaultSpecError> {
    let err = |reason: String| FaultSpecError {
        entry: entry.to_string(),
        reason,
    };
    let (body, when) = match entry.split_once('@') {
        Some((b, w)) => (b, parse_when(w).map_err(err)?),
        None => (entry, When::Always),
    };
    let mut parts = body.split(':');
    let kind = parts.next().unwrap_or_default();
    let mut keys: Vec<(&str, &str)> = Vec::new();
    for kv in parts {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| err(format!("expected KEY=VALUE, got '{kv}'")))?;
        keys.push((k, v));
    }
    let mut take = |name: &str| -> Option<&str> {
        let i = keys.iter().position(|(k, _)| *k == name)?;
        Some(keys.remove(i).1)
    };
    let num = |v: Option<&str>, key: &str, default: f64| -> Result<f64, FaultSpecError> {
        match v {
            None => Ok(default),
            Some(v) => v
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| err(format!("{key}={v} is not a non-negative number"))),
        }
    };
    let model = match kind {
        "nan" => FaultModel::Nan {
            obs: num(take("obs"), "obs", 0.0)? as usize,
        },
        "inf" => FaultModel::Inf {
            obs: num(take("obs"), "obs", 0.0)? as usize,
        },
        "dropout" => FaultModel::Dropout,
        "stuck" => FaultModel::Stuck,
        "noise" => FaultModel::Noise {
            sigma: num(take("sigma"), "sigma", 1.0)? as f32,
        },
        "saturate" => FaultModel::Saturate {
            limit: num(take("limit"), "limit", 0.2)?.min(1.0) as f32,
        },
        "flip" => {
            let bits = num(take("bits"), "bits", 1.0)? as usize;
            let slot = match take("slot") {
                None => None,
                Some("a") => Some(Slot::A),
                Some("b") => Some(Slot::B),
                Some(o) => return Err(err(format!("slot={o}: expected a or b"))),
            };
            FaultModel::Flip { bits, slot }
        }
        other => return Err(err(format!("unknown kind '{other}'; known: {KINDS}"))),
    };
    if let Some((k, _)) = keys.first() {
        return Err(err(format!("unknown key '{k}' for {kind}")));
    }
    Ok(Fault { model, when })
}

fn parse_when(w: &str) -> Result<When, String> {
    let bad = || format!("bad window '@{w}': expected @S..E, @S, @S.. or @p=P");
    if let Some(p) = w.strip_prefix("p=") {
        let p: f64 = p.parse().map_err(|_| bad())?;
        return if (0.0..=1.0).contains(&p) {
            Ok(When::Random { p })
        } else {
            Err(format!("probability {p} is outside [0, 1]"))
        };
    }
    let step = |s: &str| s.parse::<usize>().map_err(|_| bad());
    match w.split_once("..") {
        Some((a, "")) => Ok(When::Window {
            start: step(a)?,
            end: None,
        }),
        Some((a, b)) => {
            let (start, end) = (step(a)?, step(b)?);
            if end <= start {
                return Err(format!("empty window {start}..{end}"));
            }
            Ok(When::Window {
                start,
                end: Some(end),
            })
        }
        None => {
            let s = step(w)?;
            Ok(When::Window {
                start: s,
                end: Some(s + 1),
            })
        }
    }
}

impl When {
    /// Whether the fault is active at `step`; draws from `rng` only for [`When::Random`].
    pub fn active(&self, step: usize, rng: &mut ChaCha8Rng) -> bool {
        match *self {
            When::Always => true,
            When::Window { start, end } => step >= start && end.is_none_or(|e| step < e),
            When::Random { p } => rng.random_bool(p),
        }
    }
}

/// The sensor / actuator faults active in one step, resolved from the spec.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActiveFaults {
    /// Models active this step (flash flips excluded).
    pub models: Vec<FaultModel>,
}

impl ActiveFaults {
    /// Whether any active model is of the same kind as `name`.
    pub fn has(&self, name: &str) -> bool {
        self.models.iter().any(|m| m.name() == name)
    }
}

impl FaultSpec {
    /// Faults active at `step` (a fresh draw for random ones).
    pub fn active(&self, step: usize, rng: &mut ChaCha8Rng) -> ActiveFaults {
        let models = self
            .faults
            .iter()
            .filter(|f| !matches!(f.model, FaultModel::Flip { .. }))
            .filter(|f| f.when.active(step, rng))
            .map(|f| f.model)
            .collect();
        ActiveFaults { models }
    }

    /// The flash flips requested: `(bits, slot)` per entry.
    pub fn flips(&self) -> impl Iterator<Item = (usize, Option<Slot>)> + '_ {
        self.faults.iter().filter_map(|f| match f.model {
            FaultModel::Flip { bits, slot } => Some((bits, slot)),
            _ => None,
        })
    }

    /// Whether the spec is empty.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind_and_window() {
        let s: FaultSpec =
            "nan:obs=2@5..8, inf@3, dropout@10.., stuck@p=0.5, noise:sigma=0.3, saturate:limit=0.5@1..2, flip:bits=3:slot=b"
                .parse()
                .unwrap();
        assert_eq!(s.faults.len(), 7);
        assert_eq!(
            s.faults[0],
            Fault {
                model: FaultModel::Nan { obs: 2 },
                when: When::Window {
                    start: 5,
                    end: Some(8)
                }
            }
        );
        assert_eq!(
            s.faults[1].when,
            When::Window {
                start: 3,
                end: Some(4)
            }
        );
        assert_eq!(
            s.faults[2].when,
            When::Window {
                start: 10,
                end: None
            }
        );
        assert_eq!(s.faults[3].when, When::Random { p: 0.5 });
        assert_eq!(s.faults[4].model, FaultModel::Noise { sigma: 0.3 });
        assert_eq!(s.faults[5].model, FaultModel::Saturate { limit: 0.5 });
        assert_eq!(
            s.faults[6].model,
            FaultModel::Flip {
                bits: 3,
                slot: Some(Slot::B)
            }
        );
        assert_eq!(s.flips().collect::<Vec<_>>(), vec![(3, Some(Slot::B))]);
    }

    #[test]
    fn bad_specs_say_what_is_wrong() {
        let e = "smoke".parse::<FaultSpec>().unwrap_err();
        assert!(e.to_string().contains("unknown kind 'smoke'"), "{e}");
        let e = "nan@9..3".parse::<FaultSpec>().unwrap_err();
        assert!(e.to_string().contains("empty window"), "{e}");
        let e = "noise:sigma=-1".parse::<FaultSpec>().unwrap_err();
        assert!(e.to_string().contains("non-negative"), "{e}");
        let e = "noise:colour=pink".parse::<FaultSpec>().unwrap_err();
        assert!(e.to_string().contains("unknown key 'colour'"), "{e}");
        let e = "stuck@p=2".parse::<FaultSpec>().unwrap_err();
        assert!(e.to_string().contains("outside [0, 1]"), "{e}");
    }

    #[test]
    fn windows_are_half_open() {
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let w = When::Window {
            start: 2,
            end: Some(4),
        };
        let on: Vec<bool> = (0..5).map(|t| w.active(t, &mut rng)).collect();
        assert_eq!(on, [false, false, true, true, false]);
    }
}
