//! Network forward passes for the certificate and the policies, in three strategies:
//! from scratch with the reference kernels (the spec), with the first DRC layer's observation part
//! computed once (reuse), and reuse plus blocked multi-candidate kernels (fast).
//!
//! All three produce the same bits: reuse splits each first-layer sum at `obs_dim` without
//! changing its order, and the blocked kernels keep each channel's order (see `fmlp`, `qmlp`).

use crate::bundle::{Bundle, Network, Precision, MAX_ACT, MAX_OBS, MAX_WIDTH};
use crate::fmlp::{self, F32Layer};
use crate::qmlp::{self, BlockOut, Centred, I8Layer, MAX_OUT};
use crate::requant::Rounding;

/// Candidates per block in the fast line search (block buffers on the stack: int8 3 × 2 KiB,
/// f32 3 × 4 KiB per call).
pub const BLOCK: usize = fmlp::BLOCK;

/// How the certificate of several candidates is computed. All give identical bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LineSearch {
    /// Every candidate from scratch with the reference kernels (the specification).
    Scratch,
    /// Reference kernels, but the observation part of the first DRC layer is computed once.
    Reuse,
    /// Reuse plus blocked kernels that evaluate up to [`BLOCK`] candidates per weight pass.
    Blocked,
}

/// Observation-dependent state shared by all candidates of one call.
pub(crate) struct Prepared {
    /// Normalised observation `(obs - mean) / std`.
    pub norm: [f32; MAX_OBS],
    pub obs_dim: usize,
    /// First trunk layer partial sums over the observation inputs (f32 or int8 accumulators).
    partial: Partial,
}

enum Partial {
    F([f32; MAX_WIDTH]),
    Q([i32; MAX_WIDTH]),
}

type Act = [f32; MAX_ACT];

impl Bundle<'_> {
    fn mode(&self) -> Rounding {
        self.parts.header.rounding
    }

    /// Normalise a (validated) observation.
    pub(crate) fn normalise(&self, obs: &[f32]) -> [f32; MAX_OBS] {
        let h = &self.parts.header;
        let mut norm = [0.0f32; MAX_OBS];
        for (((n, o), m), s) in norm
            .iter_mut()
            .zip(obs)
            .zip(h.obs_mean.iter())
            .zip(h.obs_std.iter())
        {
            *n = (o - m) / s;
        }
        norm
    }

    /// Normalise and compute the first DRC layer's observation part.
    pub(crate) fn prepare(&self, obs: &[f32]) -> Prepared {
        let norm = self.normalise(obs);
        let obs_dim = usize::from(self.parts.header.obs_dim);
        let nobs = norm.get(..obs_dim).unwrap_or(&norm);
        let trunk = &self.parts.drc.trunk;
        let partial = match self.parts.header.precision {
            Precision::F32 => {
                let mut p = [0.0f32; MAX_WIDTH];
                if let Some(l) = trunk.layers.first().and_then(F32Layer::of) {
                    fmlp::reference::partial_f32(&l, nobs, &mut p);
                }
                Partial::F(p)
            }
            Precision::Int8 => {
                let mut q = [0i8; MAX_OBS];
                qmlp::quantize_input(nobs, trunk.input_scale, trunk.input_zero, &mut q);
                let mut p = [0i32; MAX_WIDTH];
                if let Some(l) = trunk.layers.first().and_then(I8Layer::of) {
                    qmlp::reference::partial_i8(&l, q.get(..obs_dim).unwrap_or(&q), &mut p);
                }
                Partial::Q(p)
            }
        };
        Prepared {
            norm,
            obs_dim,
            partial,
        }
    }

    /// Policy pre-tanh means of `net` at the normalised observation (reference kernels).
    /// Policy pre-tanh means of `net` at the normalised observation: reference kernels
    /// (`fast = false`, the spec) or the fast kernels with a block of one (same bits).
    pub(crate) fn policy_means(
        &self,
        net: &Network<'_>,
        norm: &[f32],
        fast: bool,
    ) -> [f32; MAX_OUT] {
        let obs_dim = usize::from(self.parts.header.obs_dim);
        let x = norm.get(..obs_dim).unwrap_or(norm);
        let mut out = [0.0f32; MAX_OUT];
        match (self.parts.header.precision, fast) {
            (Precision::F32, false) => copy(&mut out, &f32_net(net, x, None)),
            (Precision::F32, true) => {
                let mut xb: fmlp::Block<1> = [[0.0; 1]; MAX_WIDTH];
                for (d, v) in xb.iter_mut().zip(x) {
                    *d = [*v];
                }
                let mut t0: fmlp::Block<1> = [[0.0; 1]; MAX_WIDTH];
                let mut t1: fmlp::Block<1> = [[0.0; 1]; MAX_WIDTH];
                let in_t0 = f32_block_net(net, fmlp::Start::Bias, &xb, &mut t0, &mut t1);
                let res = if in_t0 { &t0 } else { &t1 };
                for (o, r) in out.iter_mut().zip(res.iter()) {
                    *o = r[0];
                }
            }
            (Precision::Int8, false) => {
                let mut q = [0i8; MAX_WIDTH];
                qmlp::quantize_input(x, net.input_scale, net.input_zero, &mut q);
                out = i8_net(net, self.mode(), q.get(..obs_dim).unwrap_or(&q), None).1;
            }
            (Precision::Int8, true) => {
                let zp = i16::from(net.input_zero);
                let mut xc: [Centred; 1] = [[0; MAX_WIDTH]];
                for (d, v) in xc[0].iter_mut().zip(x) {
                    *d = i16::from(qmlp::quantize_one(*v, net.input_scale, net.input_zero)) - zp;
                }
                let mut s0: [Centred; 1] = [[0; MAX_WIDTH]];
                let mut s1: [Centred; 1] = [[0; MAX_WIDTH]];
                let mut o = [[0.0f32; MAX_OUT]; 1];
                i8_block_head(net, self.mode(), &xc, &mut s0, &mut s1, &mut o);
                out = o[0];
            }
        }
        out
    }

    /// `(μ, raw log σ)` per row for one action, from scratch (the specification).
    pub(crate) fn drc_scratch(
        &self,
        norm: &[f32],
        act: &[f32],
    ) -> ([f32; MAX_OUT], [f32; MAX_OUT]) {
        let obs_dim = usize::from(self.parts.header.obs_dim);
        let act_dim = usize::from(self.parts.header.act_dim);
        let mut x = [0.0f32; MAX_WIDTH];
        for (xi, v) in x
            .iter_mut()
            .zip(norm.iter().take(obs_dim).chain(act.iter().take(act_dim)))
        {
            *xi = *v;
        }
        let x = x.get(..obs_dim + act_dim).unwrap_or(&x);
        self.drc_from(x, None)
    }

    /// `(μ, raw log σ)` for one action reusing the prepared first-layer partial sums.
    pub(crate) fn drc_reuse(
        &self,
        prep: &Prepared,
        act: &[f32],
    ) -> ([f32; MAX_OUT], [f32; MAX_OUT]) {
        let act_dim = usize::from(self.parts.header.act_dim);
        self.drc_from(act.get(..act_dim).unwrap_or(act), Some(prep))
    }

    /// Trunk + heads with the reference kernels; with `prep`, `x` is only the action tail.
    fn drc_from(&self, x: &[f32], prep: Option<&Prepared>) -> ([f32; MAX_OUT], [f32; MAX_OUT]) {
        let drc = &self.parts.drc;
        let mut mu = [0.0f32; MAX_OUT];
        let mut ls = [0.0f32; MAX_OUT];
        match self.parts.header.precision {
            Precision::F32 => {
                let part = match prep.map(|p| &p.partial) {
                    Some(Partial::F(p)) => prep.map(|pr| (p.as_slice(), pr.obs_dim)),
                    _ => None,
                };
                let t = f32_net(&drc.trunk, x, part);
                let n = usize::from(drc.trunk.layers.last().map(|l| l.n_out).unwrap_or(0));
                let t = t.get(..n).unwrap_or(&t);
                copy(&mut mu, &f32_net(&drc.mu, t, None));
                copy(&mut ls, &f32_net(&drc.log_sigma, t, None));
            }
            Precision::Int8 => {
                let trunk = &drc.trunk;
                let mut q = [0i8; MAX_WIDTH];
                qmlp::quantize_input(x, trunk.input_scale, trunk.input_zero, &mut q);
                let q = q.get(..x.len()).unwrap_or(&q);
                let part = match prep.map(|p| &p.partial) {
                    Some(Partial::Q(p)) => prep.map(|pr| (p.as_slice(), pr.obs_dim)),
                    _ => None,
                };
                let (t, _) = i8_net(trunk, self.mode(), q, part);
                let n = usize::from(trunk.layers.last().map(|l| l.n_out).unwrap_or(0));
                let t = t.get(..n).unwrap_or(&t);
                mu = i8_net(&drc.mu, self.mode(), t, None).1;
                ls = i8_net(&drc.log_sigma, self.mode(), t, None).1;
            }
        }
        (mu, ls)
    }

    /// `(μ, raw log σ)` for `acts.len() <= BLOCK` candidates with the blocked kernels.
    pub(crate) fn drc_block(
        &self,
        prep: &Prepared,
        acts: &[Act],
        mu: &mut [[f32; MAX_OUT]; BLOCK],
        ls: &mut [[f32; MAX_OUT]; BLOCK],
    ) {
        let drc = &self.parts.drc;
        let act_dim = usize::from(self.parts.header.act_dim);
        let nb = acts.len().min(BLOCK);
        match &prep.partial {
            Partial::F(partial) => {
                let mut x: fmlp::Block<BLOCK> = [[0.0; BLOCK]; MAX_WIDTH];
                for (j, xj) in x.iter_mut().take(act_dim).enumerate() {
                    for (v, a) in xj.iter_mut().zip(acts.iter().take(nb)) {
                        *v = a.get(j).copied().unwrap_or(0.0);
                    }
                }
                let mut t0: fmlp::Block<BLOCK> = [[0.0; BLOCK]; MAX_WIDTH];
                let mut t1: fmlp::Block<BLOCK> = [[0.0; BLOCK]; MAX_WIDTH];
                let start = fmlp::Start::Partial(partial, prep.obs_dim);
                let trunk_out = f32_block_net(&drc.trunk, start, &x, &mut t0, &mut t1);
                let (a, b) = if trunk_out {
                    (&t0, &mut t1)
                } else {
                    (&t1, &mut t0)
                };
                // a holds the trunk output; run each head into scratch buffers.
                // The trunk input buffer is the heads' second scratch (RAM).
                let h0 = &mut x;
                for (net, dst) in [(&drc.mu, &mut *mu), (&drc.log_sigma, &mut *ls)] {
                    let in_out = f32_block_net(net, fmlp::Start::Bias, a, b, h0);
                    let res = if in_out { &*b } else { &*h0 };
                    for (r, row) in res.iter().take(MAX_OUT).enumerate() {
                        for (lane, d) in row.iter().zip(dst.iter_mut()) {
                            if let Some(o) = d.get_mut(r) {
                                *o = *lane;
                            }
                        }
                    }
                }
            }
            Partial::Q(partial) => {
                let trunk = &drc.trunk;
                let zp = i16::from(trunk.input_zero);
                let mut x: [Centred; BLOCK] = [[0; MAX_WIDTH]; BLOCK];
                for (xb, a) in x.iter_mut().zip(acts) {
                    for (v, ai) in xb.iter_mut().zip(a.iter().take(act_dim)) {
                        *v =
                            i16::from(qmlp::quantize_one(*ai, trunk.input_scale, trunk.input_zero))
                                - zp;
                    }
                }
                let mut t0: [Centred; BLOCK] = [[0; MAX_WIDTH]; BLOCK];
                let mut t1: [Centred; BLOCK] = [[0; MAX_WIDTH]; BLOCK];
                let mode = self.mode();
                let start = qmlp::Start::Partial(partial, prep.obs_dim);
                let x_in = x.get(..nb).unwrap_or(&[]);
                let in_t0 = i8_block_trunk(trunk, mode, start, x_in, &mut t0, &mut t1);
                let (t, spare) = if in_t0 {
                    (&t0, &mut t1)
                } else {
                    (&t1, &mut t0)
                };
                let t = t.get(..nb).unwrap_or(t);
                // The trunk input and the spare trunk buffer are the heads' scratch (RAM).
                for (net, dst) in [(&drc.mu, &mut *mu), (&drc.log_sigma, &mut *ls)] {
                    let out = dst.get_mut(..nb).unwrap_or(&mut []);
                    i8_block_head(net, mode, t, &mut x, spare, out);
                }
            }
        }
    }
}

fn copy(dst: &mut [f32; MAX_OUT], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
    }
}

/// Reference f32 forward through all layers; with `partial`, layer 0 is finished from it and `x`
/// is the tail of the input.
fn f32_net(net: &Network<'_>, x: &[f32], partial: Option<(&[f32], usize)>) -> [f32; MAX_WIDTH] {
    let mut a = [0.0f32; MAX_WIDTH];
    let mut b = [0.0f32; MAX_WIDTH];
    for (i, layer) in net.layers.iter().enumerate() {
        let Some(l) = F32Layer::of(layer) else { break };
        match (i, partial) {
            (0, Some((p, j0))) => fmlp::reference::finish_dense_f32(&l, p, j0, x, &mut b),
            (0, None) => fmlp::reference::dense_f32(&l, x, &mut b),
            _ => fmlp::reference::dense_f32(&l, &a, &mut b),
        }
        core::mem::swap(&mut a, &mut b);
    }
    a
}

/// Reference int8 forward; returns (int8 output of a requantizing last layer, f32 output of a
/// dequantizing last layer).
fn i8_net(
    net: &Network<'_>,
    mode: Rounding,
    x: &[i8],
    partial: Option<(&[i32], usize)>,
) -> ([i8; MAX_WIDTH], [f32; MAX_OUT]) {
    let mut a = [0i8; MAX_WIDTH];
    let mut b = [0i8; MAX_WIDTH];
    let mut f = [0.0f32; MAX_OUT];
    for (i, layer) in net.layers.iter().enumerate() {
        let Some(l) = I8Layer::of(layer) else { break };
        let out = match l.out {
            crate::bundle::I8Output::Dequant { .. } => qmlp::Out::Float(&mut f),
            crate::bundle::I8Output::Requant { .. } => qmlp::Out::Int8(&mut b),
        };
        match (i, partial) {
            (0, Some((p, j0))) => qmlp::reference::finish_dense_i8(&l, mode, p, j0, x, out),
            (0, None) => qmlp::reference::dense_i8(&l, mode, x, out),
            _ => qmlp::reference::dense_i8(&l, mode, &a, out),
        }
        core::mem::swap(&mut a, &mut b);
    }
    (a, f)
}

/// Blocked f32 forward. Input in `x`; returns `true` if the output is in `t0`, `false` if in `t1`.
fn f32_block_net<const B: usize>(
    net: &Network<'_>,
    start: fmlp::Start<'_>,
    x: &fmlp::Block<B>,
    t0: &mut fmlp::Block<B>,
    t1: &mut fmlp::Block<B>,
) -> bool {
    let mut in_t0 = true;
    for (i, layer) in net.layers.iter().enumerate() {
        let Some(l) = F32Layer::of(layer) else { break };
        let s = if i == 0 { start } else { fmlp::Start::Bias };
        match (i, in_t0) {
            (0, _) => fmlp::dense_f32_block(&l, s, x.as_slice(), t0.as_mut_slice()),
            (_, true) => fmlp::dense_f32_block(&l, s, t0.as_slice(), t1.as_mut_slice()),
            (_, false) => fmlp::dense_f32_block(&l, s, t1.as_slice(), t0.as_mut_slice()),
        }
        if i > 0 {
            in_t0 = !in_t0;
        }
    }
    in_t0
}

/// Blocked int8 trunk (all layers requantize). Returns `true` if the output is in `t0`.
fn i8_block_trunk(
    net: &Network<'_>,
    mode: Rounding,
    start: qmlp::Start<'_>,
    x: &[Centred],
    t0: &mut [Centred; BLOCK],
    t1: &mut [Centred; BLOCK],
) -> bool {
    let nb = x.len();
    let mut in_t0 = true;
    for (i, layer) in net.layers.iter().enumerate() {
        let Some(l) = I8Layer::of(layer) else { break };
        if i == 0 {
            qmlp::dense_i8_block(
                &l,
                mode,
                start,
                x,
                BlockOut::Centred(t0.get_mut(..nb).unwrap_or(&mut [])),
            );
            continue;
        }
        let (src, dst) = if in_t0 {
            (&*t0, &mut *t1)
        } else {
            (&*t1, &mut *t0)
        };
        qmlp::dense_i8_block(
            &l,
            mode,
            qmlp::Start::Bias,
            src.get(..nb).unwrap_or(&[]),
            BlockOut::Centred(dst.get_mut(..nb).unwrap_or(&mut [])),
        );
        in_t0 = !in_t0;
    }
    in_t0
}

/// Blocked int8 head or policy: requantizing hidden layers (ping-pong in `s0`/`s1`), dequantizing last layer.
fn i8_block_head(
    net: &Network<'_>,
    mode: Rounding,
    x: &[Centred],
    s0: &mut [Centred],
    s1: &mut [Centred],
    out: &mut [[f32; MAX_OUT]],
) {
    let nb = x.len();
    let (mut src_is_x, mut in_s0) = (true, false);
    let count = net.layers.len();
    for (i, layer) in net.layers.iter().enumerate() {
        let Some(l) = I8Layer::of(layer) else { break };
        let (src, dst): (&[Centred], &mut [Centred]) = match (src_is_x, in_s0) {
            (true, _) => (x, &mut *s0),
            (false, true) => (&*s0, &mut *s1),
            (false, false) => (&*s1, &mut *s0),
        };
        let src = src.get(..nb).unwrap_or(&[]);
        if i + 1 == count {
            qmlp::dense_i8_block(&l, mode, qmlp::Start::Bias, src, BlockOut::Float(out));
            return;
        }
        let dst = dst.get_mut(..nb).unwrap_or(&mut []);
        qmlp::dense_i8_block(&l, mode, qmlp::Start::Bias, src, BlockOut::Centred(dst));
        in_s0 = src_is_x || !in_s0;
        src_is_x = false;
    }
}
