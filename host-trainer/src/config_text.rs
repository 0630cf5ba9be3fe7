//! The run configuration inside a checkpoint, as TOML text.
//!
//! Why: checkpoints are postcard, which is not self-describing, so a configuration written as
//! postcard fields stops loading the moment a setting is added. As TOML text (the same text as
//! the run's `config.toml`) a checkpoint written before a new setting existed still loads, the
//! new setting taking its default (`TrainConfig` is `#[serde(default)]`). Floats round-trip
//! exactly: TOML's writer prints the shortest decimal that parses back to the same value.

use serde::{de::Error as _, ser::Error as _, Deserialize, Deserializer, Serializer};

use crate::config::TrainConfig;

/// Serialize `cfg` as its TOML text (`#[serde(with = "crate::config_text")]`).
///
/// # Errors
/// A configuration TOML cannot represent (not produced by `TrainConfig`'s fields).
pub fn serialize<S: Serializer>(cfg: &TrainConfig, s: S) -> Result<S::Ok, S::Error> {
    let text = toml::to_string(cfg).map_err(S::Error::custom)?;
    s.serialize_str(&text)
}

/// Deserialize a configuration written by [`serialize`].
///
/// # Errors
/// Text that is not a configuration of this trainer (an unknown key, a wrong type).
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<TrainConfig, D::Error> {
    let text = String::deserialize(d)?;
    toml::from_str(&text).map_err(D::Error::custom)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[derive(Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Holder {
        #[serde(with = "crate::config_text")]
        config: TrainConfig,
        after: u32,
    }

    #[test]
    fn every_preset_round_trips_through_postcard_exactly_and_a_missing_key_takes_its_default() {
        for preset in ["paper", "quick", "deploy"] {
            for task in ["cartpole-move", "quadrotor", "point-goal", "car-goal"] {
                let cfg = TrainConfig::resolve(preset, task, &[]).unwrap();
                let h = Holder {
                    config: cfg,
                    after: 7,
                };
                let bytes = postcard::to_allocvec(&h).unwrap();
                let back: Holder = postcard::from_bytes(&bytes).unwrap();
                assert_eq!(back, h, "{preset} {task}");
            }
        }
        // A checkpoint from before `constraint_from_obs` existed: the key is absent.
        let cfg = TrainConfig::resolve("paper", "point-goal", &[]).unwrap();
        let text = toml::to_string(&cfg).unwrap();
        let old: String = text
            .lines()
            .filter(|l| !l.starts_with("constraint_from_obs"))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_ne!(old, text);
        let back: TrainConfig = toml::from_str(&old).unwrap();
        assert_eq!(back, cfg);
    }
}
