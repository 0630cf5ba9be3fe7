//! The int8 exporter on a synthetic f32 bundle (`firmware_sim::synthetic`, cartpole-move shapes,
//! hidden 64, thresholds at the median certificate so both filter branches occur).
//!
//! # The bound
//! Every layer's `E_c` and the certificate bound are derived in `shield_core::error_bound`
//! (shared with shield-core's own int8-against-f32 test) and checked on every state.
//!
//! # Decisions
//! Where the f32 certificate of the proposed action is farther than that bound from the
//! threshold (`|Z_f32 + δ − thr| > B`), int8 and f32 must take the same branch at `k = 1`: both
//! pass (same executed action, bit for bit) or both intervene. That is asserted on every such
//! state; the agreement on all states is measured and printed (and is at least the share of
//! such states, which is the bound this test can justify).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use firmware_sim::synthetic::{bundle, Synthetic};
use host_trainer::quantize::{
    agreement, f32_layer_outputs, normalise, observation_sample, quantize_bundle, NetQuant,
    QuantizeError, QuantizeOptions,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shield_core::certificate::combine;
use shield_core::fmlp::F32Layer;
use shield_core::qmlp::{self, I8Layer, Out};
use shield_core::{
    encoded_len, error_bound, write_bundle, Bundle, BundleParts, Header, NetId, Network, Precision,
    Rounding, Tensors,
};
use tasks::TaskId;

fn f32_bundle() -> Vec<u8> {
    bundle(&Synthetic::new(TaskId::CartpoleMove))
}

fn opts(seed: u64) -> QuantizeOptions {
    QuantizeOptions {
        task: None,
        samples: 1024,
        seed,
    }
}

fn write(parts: &BundleParts<'_>) -> Vec<u8> {
    let mut out = vec![0u8; encoded_len(parts)];
    let n = write_bundle(parts, &mut out).unwrap();
    out.truncate(n);
    out
}

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn le(xs: &[f32]) -> Vec<u8> {
    xs.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn int8_bundle_parses_with_the_same_header() {
    let fb = f32_bundle();
    let q = quantize_bundle(&fb, &opts(1)).unwrap();
    let (bf, bq) = (
        Bundle::parse(&fb).unwrap(),
        Bundle::parse(&q.bytes).unwrap(),
    );
    let hq = bq.header();
    assert_eq!(hq.precision, Precision::Int8);
    assert_eq!(hq.rounding, Rounding::Double);
    let back = Header {
        precision: Precision::F32,
        rounding: bf.header().rounding,
        ..hq.clone()
    };
    assert_eq!(&back, bf.header(), "only precision and rounding change");
    assert_eq!(q.task, TaskId::CartpoleMove);
    assert_eq!(q.samples, 1024);
    let (pf, pq) = (bf.parts(), bq.parts());
    let pairs = [
        (&pf.drc.trunk, &pq.drc.trunk, NetId::Trunk),
        (&pf.drc.mu, &pq.drc.mu, NetId::MuHead),
        (&pf.drc.log_sigma, &pq.drc.log_sigma, NetId::LogSigmaHead),
        (&pf.shield, &pq.shield, NetId::Shield),
        (
            pf.main.as_ref().unwrap(),
            pq.main.as_ref().unwrap(),
            NetId::Main,
        ),
    ];
    for (nf, nq, id) in pairs {
        let meta = q.net(id).unwrap();
        assert_eq!(nq.input_scale, meta.layers[0].input.scale, "{id:?}");
        assert_eq!(nq.layers.len(), nf.layers.len());
        for (lf, lq) in nf.layers.iter().zip(&nq.layers) {
            assert_eq!((lf.n_in, lf.n_out, lf.relu), (lq.n_in, lq.n_out, lq.relu));
            assert!(matches!(lq.tensors, Tensors::I8 { .. }));
        }
    }
    // The heads read the trunk's int8 output: its scale and zero point.
    let trunk_out = q
        .net(NetId::Trunk)
        .unwrap()
        .layers
        .last()
        .unwrap()
        .output
        .unwrap();
    for head in [&pq.drc.mu, &pq.drc.log_sigma] {
        assert_eq!(
            (head.input_scale, head.input_zero),
            (trunk_out.scale, trunk_out.zero)
        );
    }
}

#[test]
fn same_input_and_seed_give_identical_bytes() {
    let fb = f32_bundle();
    let a = quantize_bundle(&fb, &opts(5)).unwrap();
    let b = quantize_bundle(&fb, &opts(5)).unwrap();
    assert_eq!(a.bytes, b.bytes);
    assert_eq!(a, b);
    // The seed reaches the sample: another seed gives other activation ranges.
    let c = quantize_bundle(&fb, &opts(6)).unwrap();
    assert_ne!(a.bytes, c.bytes);
}

#[test]
fn sample_is_seeded_and_in_bounds() {
    let spec = tasks::spec(TaskId::CartpoleMove);
    let (o1, a1) = observation_sample(TaskId::CartpoleMove, 300, 9, &spec.act_low, &spec.act_high);
    let (o2, a2) = observation_sample(TaskId::CartpoleMove, 300, 9, &spec.act_low, &spec.act_high);
    assert_eq!((o1.len(), a1.len()), (300, 300));
    assert_eq!((&o1, &a1), (&o2, &a2));
    assert!(o1.iter().all(|o| o.len() == spec.obs_dim));
    assert!(a1
        .iter()
        .flatten()
        .all(|&a| (spec.act_low[0]..=spec.act_high[0]).contains(&a)));
    // Spread over several episodes: not one trajectory (at most ceil(300/16) = 19 states each).
    let starts = o1.windows(2).filter(|w| w[0] == w[1]).count();
    assert_eq!(
        starts, 0,
        "consecutive duplicates would mean a stuck sampler"
    );
}

#[test]
fn errors_name_the_problem() {
    let fb = f32_bundle();
    let q = quantize_bundle(&fb, &opts(1)).unwrap();
    assert_eq!(
        quantize_bundle(&q.bytes, &opts(1)).unwrap_err(),
        QuantizeError::NotF32 {
            precision: Precision::Int8
        }
    );
    assert!(matches!(
        quantize_bundle(&fb[..fb.len() - 1], &opts(1)).unwrap_err(),
        QuantizeError::Parse(_)
    ));
    let quad = QuantizeOptions {
        task: Some(TaskId::Quadrotor),
        ..opts(1)
    };
    let e = quantize_bundle(&fb, &quad).unwrap_err();
    assert_eq!(
        e,
        QuantizeError::TaskMismatch {
            task: TaskId::Quadrotor,
            field: "obs_dim",
            bundle: 4,
            task_value: tasks::spec(TaskId::Quadrotor).obs_dim,
        }
    );
    assert!(e.to_string().contains("--task"), "{e}");
    let none = QuantizeOptions {
        samples: 0,
        ..opts(1)
    };
    assert_eq!(
        quantize_bundle(&fb, &none).unwrap_err(),
        QuantizeError::NoSamples
    );

    // A header task name that is no task: an error unless --task says which plant to use.
    let bf = Bundle::parse(&fb).unwrap();
    let mut parts = bf.parts().clone();
    parts.header.task = heapless::String::try_from("not-a-task").unwrap();
    let renamed = write(&parts);
    let e = quantize_bundle(&renamed, &opts(1)).unwrap_err();
    assert_eq!(
        e,
        QuantizeError::UnknownTask {
            name: "not-a-task".into()
        }
    );
    let given = QuantizeOptions {
        task: Some(TaskId::CartpoleMove),
        ..opts(1)
    };
    assert!(quantize_bundle(&renamed, &given).is_ok());
}

/// Replace shield-policy layer 1 (ReLU, requantizing) channel `c`'s weights (times `w_mul`) and
/// bias.
fn with_shield_channel(fb: &[u8], c: usize, w_mul: f32, bias: f32) -> Vec<u8> {
    let bf = Bundle::parse(fb).unwrap();
    let l = F32Layer::of(&bf.parts().shield.layers[1]).unwrap();
    let mut w = f32s(l.w);
    let mut b = f32s(l.b);
    for v in &mut w[c * l.n_in..(c + 1) * l.n_in] {
        *v *= w_mul;
    }
    b[c] = bias;
    let (wb, bb) = (le(&w), le(&b));
    let mut parts = bf.parts().clone();
    parts.shield.layers[1].tensors = Tensors::F32 {
        weights: &wb,
        bias: &bb,
    };
    write(&parts)
}

#[test]
fn huge_channel_is_a_multiplier_overflow_naming_it() {
    // Channel 3: weights x1e14 and a bias that keeps it dead (ReLU 0) on every state, so the
    // layer's output range stays ordinary while s_in·s_w/s_out is far above 2^30.
    let bad = with_shield_channel(&f32_bundle(), 3, 1e14, -1e22);
    // (Not `expect_err`: its message would print the whole bundle.)
    let Err(e) = quantize_bundle(&bad, &opts(1)) else {
        panic!("a channel with weights x1e14 must not quantize")
    };
    match e {
        QuantizeError::MultiplierOverflow {
            net: NetId::Shield,
            layer: 1,
            channel: 3,
            multiplier,
        } => assert!(multiplier >= 2f64.powi(30)),
        other => panic!("expected a multiplier overflow at shield layer 1 channel 3, got {other}"),
    }
    assert!(
        e.to_string().contains("shield policy layer 1 channel 3"),
        "{e}"
    );
}

#[test]
fn negligible_channel_gets_a_raised_scale_not_a_constant_output() {
    // A dead unit as training leaves it (weights ~1e-31, seen in the shipped cartpole bundle):
    // its multiplier would underflow to q = 0; the exporter raises its weight scale instead.
    let tiny = with_shield_channel(&f32_bundle(), 7, 1e-30, 0.25);
    let q = quantize_bundle(&tiny, &opts(1)).unwrap();
    let meta = &q.net(NetId::Shield).unwrap().layers[1];
    assert_eq!(meta.floored, vec![7]);
    // Its output is its bias, relu(0.25), reproduced to within one output step.
    let bq = Bundle::parse(&q.bytes).unwrap();
    let shield = &bq.parts().shield;
    let x = vec![0.1f32; 4];
    let mut x0 = vec![0i8; 4];
    qmlp::quantize_input(&x, shield.input_scale, shield.input_zero, &mut x0);
    let mut h = vec![0i8; 64];
    let l0 = I8Layer::of(&shield.layers[0]).unwrap();
    qmlp::reference::dense_i8(&l0, Rounding::Double, &x0, Out::Int8(&mut h));
    let mut y = vec![0i8; 64];
    let l1 = I8Layer::of(&shield.layers[1]).unwrap();
    qmlp::reference::dense_i8(&l1, Rounding::Double, &h, Out::Int8(&mut y));
    let o = meta.output.unwrap();
    let v = o.scale * (f32::from(y[7]) - f32::from(o.zero));
    assert!(
        (v - 0.25).abs() <= o.scale,
        "dead channel gives {v}, want 0.25"
    );
    // Without the raise, q would be 0 and the channel would give exactly 0.
    assert!(v > 0.2);
}

/// One int8 network against its f32 original, layer by layer, checking `E_c` (module docs).
struct Pass {
    /// Dequantized last-layer outputs.
    out: Vec<f32>,
    /// int8 last-layer outputs (requantizing networks).
    out_q: Vec<i8>,
    /// Bound per last-layer output.
    err: Vec<f64>,
}

fn check_net(
    nq: &Network<'_>,
    nf: &Network<'_>,
    meta: &NetQuant,
    x_f: &[f32],
    x_q: Vec<i8>,
    e_in: Vec<f64>,
    worst: &mut f64,
) -> Pass {
    let ys = f32_layer_outputs(nf, x_f);
    let (mut cur, mut e) = (x_q, e_in);
    let mut out = Vec::new();
    for (li, ((lq, lf), m)) in nq
        .layers
        .iter()
        .zip(&nf.layers)
        .zip(&meta.layers)
        .enumerate()
    {
        let l = I8Layer::of(lq).unwrap();
        let f = F32Layer::of(lf).unwrap();
        let (w, b) = (f32s(f.w), f32s(f.b));
        let s_in = f64::from(m.input.scale);
        let xhat: Vec<f64> = cur
            .iter()
            .map(|&v| s_in * (f64::from(v) - f64::from(m.input.zero)))
            .collect();
        let mut yq = vec![0i8; l.n_out];
        let mut yf = vec![0f32; l.n_out];
        let deq: Vec<f32> = match m.output {
            Some(o) => {
                qmlp::reference::dense_i8(&l, Rounding::Double, &cur, Out::Int8(&mut yq));
                yq.iter()
                    .map(|&v| o.scale * (f32::from(v) - f32::from(o.zero)))
                    .collect()
            }
            None => {
                qmlp::reference::dense_i8(&l, Rounding::Double, &cur, Out::Float(&mut yf));
                yf.clone()
            }
        };
        let mut e_out = vec![0.0; l.n_out];
        for c in 0..l.n_out {
            let ch = error_bound::Channel {
                w: &w[c * l.n_in..(c + 1) * l.n_in],
                b: b[c],
                w_scale: m.w_scales[c],
                in_scale: m.input.scale,
                output: m.output.map(|o| error_bound::OutputQuant {
                    scale: o.scale,
                    zero: i32::from(o.zero),
                }),
                relu: l.relu,
            };
            let y = f64::from(ys[li][c]);
            e_out[c] = error_bound::channel(&ch, &xhat, &e, y);
            let err = (f64::from(deq[c]) - y).abs();
            assert!(
                err <= e_out[c],
                "{:?} layer {li} channel {c}: |{} - {y}| = {err} > bound {}",
                meta.net,
                deq[c],
                e_out[c]
            );
            *worst = worst.max(err / e_out[c]);
        }
        e = e_out;
        out = deq;
        cur = yq;
    }
    Pass {
        out,
        out_q: cur,
        err: e,
    }
}

/// int8 input of a network and its rounding error.
fn input(net: &Network<'_>, x: &[f32]) -> (Vec<i8>, Vec<f64>) {
    let mut q = vec![0i8; x.len()];
    qmlp::quantize_input(x, net.input_scale, net.input_zero, &mut q);
    let e = x
        .iter()
        .zip(&q)
        .map(|(&xf, &v)| {
            let xhat = f64::from(net.input_scale) * (f64::from(v) - f64::from(net.input_zero));
            (f64::from(xf) - xhat).abs()
        })
        .collect();
    (q, e)
}

#[test]
fn int8_within_the_derived_bound_and_decisions_agree() {
    check_bundle("synthetic", &f32_bundle(), &opts(1));
}

#[test]
fn shipped_bundle_within_the_derived_bound_and_decisions_agree() {
    // The committed Cartpole-Move bundle (trained weights, many dead channels with raised scales),
    // with the CLI's default options.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/cartpole-move.bin");
    let fb = std::fs::read(path).expect("weights/cartpole-move.bin is committed");
    check_bundle("shipped cartpole-move", &fb, &QuantizeOptions::default());
}

/// Quantize `fb`, then on 1000 held-out states check every layer's `E_c`, the certificate bound
/// and the decision rule of the module docs; print the figures.
fn check_bundle(name: &str, fb: &[u8], opts: &QuantizeOptions) {
    let q = quantize_bundle(fb, opts).unwrap();
    let (bf, bq) = (Bundle::parse(fb).unwrap(), Bundle::parse(&q.bytes).unwrap());
    let h = bf.header().clone();
    let (pf, pq) = (bf.parts(), bq.parts());
    let meta = |id| q.net(id).unwrap();
    // States the quantizer never saw (another seed), actions uniform in the bounds.
    let n = 1000;
    let (obs, _) = observation_sample(TaskId::CartpoleMove, n, 4242, &h.act_low, &h.act_high);
    // The same states and actions as `agreement(.., 4242)` draws.
    let mut rng = ChaCha8Rng::seed_from_u64(4242 ^ 0xA11CE);
    let (mut worst, mut worst_z, mut max_dz) = (0.0f64, 0.0f64, 0.0f64);
    for o in &obs {
        let a: Vec<f32> = (0..h.act_low.len())
            .map(|i| h.act_low[i] + (h.act_high[i] - h.act_low[i]) * rng.random::<f32>())
            .collect();
        let norm = normalise(&h, o);
        let x: Vec<f32> = norm.iter().chain(&a).copied().collect();
        let (xq, e0) = input(&pq.drc.trunk, &x);
        let t = check_net(
            &pq.drc.trunk,
            &pf.drc.trunk,
            meta(NetId::Trunk),
            &x,
            xq,
            e0,
            &mut worst,
        );
        let tf = f32_layer_outputs(&pf.drc.trunk, &x).pop().unwrap();
        let heads = [
            (&pq.drc.mu, &pf.drc.mu, NetId::MuHead),
            (&pq.drc.log_sigma, &pf.drc.log_sigma, NetId::LogSigmaHead),
        ]
        .map(|(nq, nf, id)| {
            check_net(
                nq,
                nf,
                meta(id),
                &tf,
                t.out_q.clone(),
                t.err.clone(),
                &mut worst,
            )
        });
        let [mu, ls] = heads;
        let zq = bq.z_beta(o, &a).unwrap();
        assert_eq!(
            combine(&h, &mu.out, &ls.out).to_bits(),
            zq.to_bits(),
            "the layer-by-layer int8 pass is what the bundle computes"
        );
        let zf = bf.z_beta(o, &a).unwrap();
        let bound = error_bound::z_beta(&h, &mu.err, &ls.err, &ls.out, zf);
        let dz = f64::from((zq - zf).abs());
        assert!(
            dz <= bound,
            "|z_i8 {zq} - z_f32 {zf}| = {dz} > bound {bound}"
        );
        worst_z = worst_z.max(dz / bound);
        max_dz = max_dz.max(dz);
        for (nq, nf, id) in [
            (&pq.shield, &pf.shield, NetId::Shield),
            (
                pq.main.as_ref().unwrap(),
                pf.main.as_ref().unwrap(),
                NetId::Main,
            ),
        ] {
            let (oq, e0) = input(nq, &norm);
            check_net(nq, nf, meta(id), &norm, oq, e0, &mut worst);
        }
    }
    let agree = agreement(&bf, &bq, TaskId::CartpoleMove, n, 4242).unwrap();
    let frac = |k: usize| k as f64 / agree.states as f64;
    println!(
        "{name}, {n} states: worst layer error/bound {worst:.3}; certificate error/bound {worst_z:.2e}, max |z_i8 - z_f32| {max_dz:.4}; \
         decisions: same branch {:.4}, same k {:.4}, clear of the threshold by more than |dz| {:.4}, |dz| median {:.5} p95 {:.5}, max |action difference| {:.4}",
        frac(agree.same_branch),
        frac(agree.same_k),
        frac(agree.clear),
        agree.dz_p50_p95.0,
        agree.dz_p50_p95.1,
        agree.max_da
    );
    assert_eq!(agree.states, n);
    assert!(agree.dz_p50_p95.0 <= agree.dz_p50_p95.1 && agree.dz_p50_p95.1 <= agree.max_dz);
    assert_eq!(
        agree.max_dz.to_bits(),
        (max_dz as f32).to_bits(),
        "same states, same certificates"
    );
    // Where the f32 certificate clears the threshold by more than the int8 error, the branch
    // is the same: so the agreement is at least the clear share (the bound this test justifies).
    assert_eq!(agree.clear_but_different, 0);
    assert!(agree.same_branch >= agree.clear);
    // The sample-based ranges must actually be used: int8 differs from f32 somewhere.
    assert!(worst > 0.0 && max_dz > 0.0);
}
