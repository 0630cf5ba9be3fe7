//! The f32 bundle of the current networks, built as a `bundle_build::OwnedBundle` (written by
//! `shield_core::write_bundle`) in exactly the layout of the bundle format (`docs/bundle-v1.md`):
//! DRC trunk + μ head + log-σ head; shield and main policies keep only their pre-tanh means (the
//! first `act_dim` rows of the last layer). The observation normaliser is the identity (the agent
//! networks see raw observations). The int8 bundle is quantized from this one (`crate::quantize`).
//!
//! What we evaluate is what we flash: `experiment::evaluate` runs the line search through
//! `Bundle::parse` + `filter` on these bytes.

use crate::agents::DrpoAgent;
use crate::config::TrainConfig;
use crate::drc::normal_cdf;
use crate::nn::{Activation, Mlp};
use anyhow::{anyhow, bail, Result};
use bundle_build::{OwnedBundle, OwnedLayer, OwnedNet};
use shield_core::{Header, Precision, Provenance, Rounding};

/// The layers of `net` as an owned f32 network, the last cut to its first `keep` outputs
/// (policies: means only).
fn mlp_owned(net: &Mlp, keep: Option<usize>, name: &str) -> Result<OwnedNet> {
    let n = net.layers.len();
    let mut out = Vec::with_capacity(n);
    for (l, (layer, act)) in net.layers.iter().zip(&net.activations).enumerate() {
        let relu = match act {
            Activation::Relu => true,
            Activation::Identity => false,
            other => bail!("export {name}: layer {l} has activation {other:?}; a bundle holds ReLU or identity only"),
        };
        let (n_out, n_in) = layer.w.shape();
        let rows = if l + 1 == n {
            keep.unwrap_or(n_out).min(n_out)
        } else {
            n_out
        };
        let too_wide = || anyhow!("export {name}: layer {l} too wide");
        out.push(OwnedLayer::f32(
            u16::try_from(n_in).map_err(|_| too_wide())?,
            u16::try_from(rows).map_err(|_| too_wide())?,
            relu,
            &layer.w.as_slice()[..rows * n_in],
            &layer.b[..rows],
        ));
    }
    Ok(OwnedNet::f32(out))
}

fn hv<const N: usize>(xs: &[f32], what: &str) -> Result<heapless::Vec<f32, N>> {
    heapless::Vec::from_slice(xs).map_err(|_| {
        anyhow!(
            "export: {what} has {} values, the bundle holds at most {N}",
            xs.len()
        )
    })
}

/// Where the exported networks came from.
#[derive(Clone, Debug)]
pub struct ExportInfo<'a> {
    /// Task name.
    pub task: &'a str,
    /// Action bounds.
    pub act_low: &'a [f32],
    /// Action bounds.
    pub act_high: &'a [f32],
    /// Real environment steps trained on.
    pub env_steps: u64,
    /// Source revision recorded in the bundle.
    pub source_rev: &'a str,
}

/// An f32 bundle of `agent`'s DRC, shield policy and main policy.
pub fn export_f32(agent: &DrpoAgent, cfg: &TrainConfig, info: &ExportInfo<'_>) -> Result<Vec<u8>> {
    let a_dim = info.act_low.len();
    let trunk = mlp_owned(&agent.drc.trunk, None, "DRC trunk")?;
    let mu = mlp_owned(&agent.drc.mu_head, None, "DRC mean head")?;
    let log_sigma = mlp_owned(&agent.drc.log_std_head, None, "DRC log-sigma head")?;
    let shield = mlp_owned(&agent.shield_policy.net, Some(a_dim), "shield policy")?;
    let main = mlp_owned(&agent.actor.net, Some(a_dim), "main policy")?;
    let obs_dim = agent.obs_dim();
    let header = Header {
        precision: Precision::F32,
        rounding: Rounding::Double, // ignored for f32
        task: heapless::String::try_from(info.task)
            .map_err(|_| anyhow!("export: task name {:?} too long", info.task))?,
        obs_dim: u8::try_from(obs_dim)?,
        act_dim: u8::try_from(a_dim)?,
        rows: u8::try_from(agent.rows())?,
        act_low: hv(info.act_low, "act_low")?,
        act_high: hv(info.act_high, "act_high")?,
        obs_mean: hv(&vec![0.0; obs_dim], "obs_mean")?,
        obs_std: hv(&vec![1.0; obs_dim], "obs_std")?,
        log_std_min: cfg.log_std_min,
        log_std_max: cfg.log_std_max,
        phi_inv_beta: cfg.phi_inv_beta,
        beta: normal_cdf(f64::from(cfg.phi_inv_beta)) as f32,
        line_search_n: u8::try_from(cfg.line_search_n)?,
        train_threshold: cfg.train_threshold,
        eval_threshold: cfg.eval_threshold,
        margin: 0.0,
        provenance: Provenance {
            seed: cfg.seed,
            env_steps: info.env_steps,
            source_rev: heapless::String::try_from(truncate(
                info.source_rev,
                shield_core::MAX_REVISION,
            ))
            .map_err(|_| anyhow!("export: revision too long"))?,
        },
    };
    let owned = OwnedBundle {
        header,
        trunk,
        mu,
        log_sigma,
        shield,
        main: Some(main),
    };
    owned.write().map_err(|e| anyhow!("export: {e}"))
}

fn truncate(s: &str, max: usize) -> &str {
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Matrix, MlpCache};
    use crate::seeds::{Seeds, Stream};
    use rand::Rng as _;

    /// The bundle computes what the host networks compute: Z_β (max over rows, soft-clamped σ),
    /// the shield action and the main action, on random inputs; on the unit box, the point
    /// robot's `±0.05` and an off-centre box.
    #[test]
    fn bundle_matches_host_networks() {
        for (low, high) in [(-1.0f32, 1.0f32), (-0.05, 0.05), (0.0, 2.0)] {
            let mut cfg =
                TrainConfig::resolve("quick", "cartpole-move", &["hidden=32".into()]).unwrap();
            cfg.resolve_derived(&[low], &[high]);
            let mut rng = Seeds::new(9).rng(Stream::Init);
            let agent = DrpoAgent::new(&cfg, 4, &[low], &[high], 4, 10, &mut rng);
            let info = ExportInfo {
                task: "cartpole-move",
                act_low: &[low],
                act_high: &[high],
                env_steps: 7,
                source_rev: "test",
            };
            let bytes = export_f32(&agent, &cfg, &info).unwrap();
            let bundle = shield_core::Bundle::parse(&bytes).unwrap();
            assert_eq!(bundle.header().rows, 4);
            assert_eq!(bundle.header().provenance.env_steps, 7);
            for _ in 0..20 {
                let obs: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
                let act = [rng.random_range(low..high)];
                let o = Matrix::from_vec(1, 4, obs.clone());
                let host_z = agent.z_beta(&o, &Matrix::from_vec(1, 1, act.to_vec()))[0];
                let dev_z = bundle.z_beta(&obs, &act).unwrap();
                assert!(
                    (host_z - dev_z).abs() < 1e-4 * (1.0 + host_z.abs()),
                    "box [{low}, {high}]: {host_z} vs {dev_z}"
                );
                let mut out = [0.0f32];
                bundle.shield_action(&obs, &mut out).unwrap();
                let host_h = agent
                    .shield_policy
                    .deterministic(&o, &mut MlpCache::default());
                assert!((out[0] - host_h.get(0, 0)).abs() < 1e-5);
                bundle.main_action(&obs, &mut out).unwrap();
                let host_pi = agent.actor.deterministic(&o, &mut MlpCache::default());
                assert!((out[0] - host_pi.get(0, 0)).abs() < 1e-5);
            }
        }
    }
}
