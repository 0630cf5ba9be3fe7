//! int8 against f32 on the same generated networks: the error stays within a derived bound.
//!
//! The bound is derived in `shield_core::error_bound` (shared with the quantizer's tests): every
//! layer's `E_c`, the certificate and the actions (`|Δa_i| ≤ (high_i − low_i)/2·E_m,i`, tanh is
//! 1-Lipschitz) are checked.

#![allow(clippy::too_many_arguments, clippy::needless_range_loop)] // index-heavy maths mirrors the derivation

mod support;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shield_core::certificate::{combine, squash};
use shield_core::qmlp::{self, I8Layer, Out};
use shield_core::{error_bound, Bundle, NetId, Network, Rounding};
use support::{FNet, LayerMeta, Spec, Synth};

struct Run {
    /// Dequantized outputs of the last layer.
    out: Vec<f64>,
    /// int8 outputs of the last layer (requantizing networks).
    out_q: Vec<i8>,
    /// Error bound per output.
    err: Vec<f64>,
}

/// Run an int8 network layer by layer with the crate's reference kernel, checking each layer's
/// bound against the f32 reference `f`, starting from f32 input `x_f`, int8 input `x_q` and input
/// error bound `e_in`.
fn run(
    q: &Network<'_>,
    meta: &[LayerMeta],
    f: &FNet,
    mode: Rounding,
    x_f: &[f32],
    x_q: &[i8],
    e_in: Vec<f64>,
    worst_ratio: &mut f64,
) -> Run {
    let ys = f.forward_all(x_f);
    let mut cur_q = x_q.to_vec();
    let mut e = e_in;
    let mut out = Vec::new();
    for (li, ((layer, fl), m)) in q.layers.iter().zip(&f.layers).zip(meta).enumerate() {
        let l = I8Layer::of(layer).unwrap();
        let (s_in, z_in) = (f64::from(m.input.scale), f64::from(m.input.zero));
        let xhat: Vec<f64> = cur_q
            .iter()
            .map(|&v| s_in * (f64::from(v) - z_in))
            .collect();
        let mut yq = vec![0i8; l.n_out];
        let mut yf = vec![0f32; l.n_out];
        let deq: Vec<f64> = match m.output {
            Some(o) => {
                qmlp::reference::dense_i8(&l, mode, &cur_q, Out::Int8(&mut yq));
                yq.iter()
                    .map(|&v| f64::from(o.scale) * (f64::from(v) - f64::from(o.zero)))
                    .collect()
            }
            None => {
                qmlp::reference::dense_i8(&l, mode, &cur_q, Out::Float(&mut yf));
                yf.iter().map(|&v| f64::from(v)).collect()
            }
        };
        let mut e_out = vec![0.0; l.n_out];
        for c in 0..l.n_out {
            let ch = error_bound::Channel {
                w: &fl.w[c * fl.n_in..(c + 1) * fl.n_in],
                b: fl.b[c],
                w_scale: m.w_scales[c],
                in_scale: m.input.scale,
                output: m.output.map(|o| error_bound::OutputQuant {
                    scale: o.scale,
                    zero: i32::from(o.zero),
                }),
                relu: fl.relu,
            };
            let y = f64::from(ys[li][c]);
            e_out[c] = error_bound::channel(&ch, &xhat, &e, y);
            let err = (deq[c] - y).abs();
            assert!(
                err <= e_out[c],
                "layer {li} channel {c}: |{} - {y}| = {err} > bound {}",
                deq[c],
                e_out[c]
            );
            *worst_ratio = worst_ratio.max(err / e_out[c]);
        }
        e = e_out;
        out = deq;
        cur_q = yq;
    }
    Run {
        out,
        out_q: cur_q,
        err: e,
    }
}

fn check(spec: &Spec, inputs: usize) -> (f64, f64, f64) {
    let s = Synth::new(spec);
    let fo = s.f32_owned();
    let (qo, qm) = s.int8_with_meta(256);
    let (fb, qb) = (fo.to_bytes(), qo.to_bytes());
    let (bf, bq) = (Bundle::parse(&fb).unwrap(), Bundle::parse(&qb).unwrap());
    let h = bq.header().clone();
    let parts = bq.parts();
    let mode = h.rounding;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0xB0D);
    let (mut worst_layer, mut worst_z, mut max_dz) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..inputs {
        let obs = s.random_obs(&mut rng);
        let act = s.random_act(&mut rng);
        let norm = s.normalise(&obs);
        // Certificate.
        let mut x = norm.clone();
        x.extend_from_slice(&act);
        let t = &parts.drc.trunk;
        let mut xq = vec![0i8; x.len()];
        qmlp::quantize_input(&x, t.input_scale, t.input_zero, &mut xq);
        let e0: Vec<f64> = x
            .iter()
            .zip(&xq)
            .map(|(xf, q)| {
                (f64::from(*xf)
                    - f64::from(t.input_scale) * (f64::from(*q) - f64::from(t.input_zero)))
                .abs()
            })
            .collect();
        let trunk = run(t, &qm.trunk, &s.trunk, mode, &x, &xq, e0, &mut worst_layer);
        let tf = s.trunk.forward_all(&x).pop().unwrap();
        let mu = run(
            &parts.drc.mu,
            &qm.mu,
            &s.mu,
            mode,
            &tf,
            &trunk.out_q,
            trunk.err.clone(),
            &mut worst_layer,
        );
        let ls = run(
            &parts.drc.log_sigma,
            &qm.log_sigma,
            &s.log_sigma,
            mode,
            &tf,
            &trunk.out_q,
            trunk.err,
            &mut worst_layer,
        );
        let mu_q: Vec<f32> = mu.out.iter().map(|v| *v as f32).collect();
        let ls_q: Vec<f32> = ls.out.iter().map(|v| *v as f32).collect();
        let zq = bq.z_beta(&obs, &act).unwrap();
        // The layer-by-layer composition is exactly what the crate computes.
        assert_eq!(combine(&h, &mu_q, &ls_q).to_bits(), zq.to_bits());
        let zf = bf.z_beta(&obs, &act).unwrap();
        let bound = error_bound::z_beta(&h, &mu.err, &ls.err, &ls_q, zf);
        let dz = f64::from((zq - zf).abs());
        assert!(
            dz <= bound,
            "|z_int8 {zq} - z_f32 {zf}| = {dz} > bound {bound}"
        );
        worst_z = worst_z.max(dz / bound);
        max_dz = max_dz.max(dz);
        // Shield action.
        let mut oq = vec![0i8; norm.len()];
        let sh = &parts.shield;
        qmlp::quantize_input(&norm, sh.input_scale, sh.input_zero, &mut oq);
        let e0: Vec<f64> = norm
            .iter()
            .zip(&oq)
            .map(|(xf, q)| {
                (f64::from(*xf)
                    - f64::from(sh.input_scale) * (f64::from(*q) - f64::from(sh.input_zero)))
                .abs()
            })
            .collect();
        let m = run(
            sh,
            &qm.shield,
            &s.shield,
            mode,
            &norm,
            &oq,
            e0,
            &mut worst_layer,
        );
        let mut aq = vec![0.0f32; h.act_dim as usize];
        let mut af = aq.clone();
        let mq: Vec<f32> = m.out.iter().map(|v| *v as f32).collect();
        squash(&h, &mq, NetId::Shield, &mut aq).unwrap();
        assert_eq!(aq, {
            let mut v = vec![0.0; aq.len()];
            bq.shield_action(&obs, &mut v).unwrap();
            v
        });
        bf.shield_action(&obs, &mut af).unwrap();
        for i in 0..aq.len() {
            let half = f64::from(h.act_high[i] - h.act_low[i]) / 2.0;
            let b = half * m.err[i] + 1e-5 * (1.0 + f64::from(af[i].abs()));
            assert!(
                f64::from((aq[i] - af[i]).abs()) <= b,
                "action {i}: {} vs {} > {b}",
                aq[i],
                af[i]
            );
        }
    }
    (worst_layer, worst_z, max_dz)
}

#[test]
fn int8_error_within_derived_bound_small() {
    for seed in 0..4 {
        for rounding in [Rounding::Double, Rounding::Single] {
            let mut spec = Spec::small(300 + seed);
            spec.rounding = rounding;
            let (wl, wz, dz) = check(&spec, 150);
            println!("small seed {seed} {rounding:?}: worst layer err/bound {wl:.3}, z err/bound {wz:.4}, max |dz| {dz:.4}");
        }
    }
}

#[test]
fn int8_error_within_derived_bound_paper_size() {
    let (wl, wz, dz) = check(&Spec::paper(5), 40);
    println!("paper size: worst layer err/bound {wl:.3}, z err/bound {wz:.4}, max |dz| {dz:.4}");
}
