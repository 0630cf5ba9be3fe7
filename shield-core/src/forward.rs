//! Network forward passes for the certificate and the policies, in three strategies:
//! from scratch with the reference kernels (the spec), with the first DRC layer's observation part
//! computed once (reuse), and reuse plus blocked multi-candidate kernels (fast).
//!
//! All three produce the same bits: reuse splits each first-layer sum at `obs_dim` without
//! changing its order, and the blocked kernels keep each channel's order (see `fmlp`, `qmlp`).

use crate::bundle::{Bundle, Network, Precision, MAX_ACT, MAX_OBS, MAX_WIDTH};
use crate::fmlp::{self, F32Layer, F32Panels};
use crate::qmlp::{self, I8Layer, MAX_OUT};
use crate::requant::Rounding;

/// Candidates per block in the fast line search (two `[[f32; BLOCK]; MAX_WIDTH]` block buffers
/// on the stack per call: 20 KiB at `BLOCK = 10` on 64-bit hosts, 4 KiB at 2 on 32-bit targets).
pub const BLOCK: usize = fmlp::BLOCK;

/// Whether int8 blocks stay packed i16 between int8 layers ([`qmlp::Packed`], with the fused
/// layer kernel `shield_kernels::i8_layer_double`: AVX2 on x86-64, `SMLAD` on the Cortex-M4).
/// Elsewhere they take the f32 block layout shared with the f32 kernels. Both give the same
/// bits.
const PACKED_I8: bool = qmlp::KEEP_PACKED;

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

    /// Normalise and compute the first DRC layer's observation part (with the reference
    /// kernels, or `fast`: the accelerated ones, same bits).
    pub(crate) fn prepare(&self, obs: &[f32], fast: bool) -> Prepared {
        let norm = self.normalise(obs);
        let obs_dim = usize::from(self.parts.header.obs_dim);
        let nobs = norm.get(..obs_dim).unwrap_or(&norm);
        let trunk = &self.parts.drc.trunk;
        let partial = match self.parts.header.precision {
            Precision::F32 => {
                let mut p = [0.0f32; MAX_WIDTH];
                if let Some(l) = trunk.layers.first().and_then(F32Layer::of) {
                    if fast {
                        fmlp::partial_f32_fast(&l, nobs, &mut p);
                    } else {
                        fmlp::reference::partial_f32(&l, nobs, &mut p);
                    }
                }
                Partial::F(p)
            }
            Precision::Int8 => {
                let mut q = [0i8; MAX_OBS];
                qmlp::quantize_input(nobs, trunk.input_scale, trunk.input_zero, &mut q);
                let mut p = [0i32; MAX_WIDTH];
                if let Some(l) = trunk.layers.first().and_then(I8Layer::of) {
                    let q = q.get(..obs_dim).unwrap_or(&q);
                    if fast {
                        qmlp::partial_i8_fast(&l, q, &mut p);
                    } else {
                        qmlp::reference::partial_i8(&l, q, &mut p);
                    }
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

    /// Policy pre-tanh means of `net` at the normalised observation: reference kernels
    /// (`fast = false`, the spec) or the fast kernels with a block of one (same bits).
    ///
    /// Never inlined: its block buffers then occupy the stack only during the call, not for the
    /// whole of the caller (RAM on the Cortex-M4; a call per policy evaluation costs nothing).
    #[inline(never)]
    pub(crate) fn policy_means(
        &self,
        net: &Network<'_>,
        norm: &[f32],
        fast: bool,
        pan: Option<&F32Panels<'_>>,
    ) -> [f32; MAX_OUT] {
        let obs_dim = usize::from(self.parts.header.obs_dim);
        let x = norm.get(..obs_dim).unwrap_or(norm);
        let mut out = [0.0f32; MAX_OUT];
        match (self.parts.header.precision, fast) {
            (Precision::F32, false) => copy(&mut out, &f32_net(net, x, None)),
            (Precision::Int8, true) if PACKED_I8 => {
                let mut a = qmlp::Packed::<1>::new();
                let mut b = qmlp::Packed::<1>::new();
                for (j, v) in x.iter().enumerate() {
                    b.set(j, 0, centred_i16(*v, net.input_scale, net.input_zero));
                }
                let mut res = [[0.0f32; 1]; MAX_OUT];
                let layers = &net.layers;
                i8_packed_net(
                    layers,
                    self.mode(),
                    qmlp::Start::Bias,
                    false,
                    &mut a,
                    &mut b,
                    Some(&mut res),
                    1,
                );
                for (o, r) in out.iter_mut().zip(res.iter()) {
                    *o = r[0];
                }
            }
            (_, true) => {
                // The input is the observation only: MAX_OBS rows, not MAX_WIDTH.
                let mut xb = [[0.0f32; 1]; MAX_OBS];
                for (d, v) in xb.iter_mut().zip(x) {
                    *d = match self.parts.header.precision {
                        Precision::F32 => [*v],
                        Precision::Int8 => [centred(*v, net.input_scale, net.input_zero)],
                    };
                }
                let mut t0: fmlp::Block<1> = [[0.0; 1]; MAX_WIDTH];
                let mut t1: fmlp::Block<1> = [[0.0; 1]; MAX_WIDTH];
                let in_t0 = block_net(
                    net,
                    self.mode(),
                    pan,
                    BlockStart::Bias,
                    &xb,
                    &mut t0,
                    &mut t1,
                    1,
                );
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
    ///
    /// RAM: two `MAX_WIDTH` block buffers (the trunk's ping-pong, then the trunk output and the
    /// heads' hidden layer) plus small ones for the action tail and the head outputs. A head of
    /// three or more layers needs a third wide buffer: it borrows the trunk output's, and the
    /// trunk is then recomputed for the next head (same bits; the paper's heads have one layer).
    /// Never inlined, like [`Bundle::policy_means`]: the buffers must not add to the caller's
    /// frame (the filter calls this for one and for `BLOCK` lanes).
    #[inline(never)]
    pub(crate) fn drc_block<const B: usize>(
        &self,
        prep: &Prepared,
        acts: &[Act],
        mu: &mut [[f32; MAX_OUT]; B],
        ls: &mut [[f32; MAX_OUT]; B],
        pan: Option<&F32Panels<'_>>,
    ) {
        if let (true, Partial::Q(p)) = (PACKED_I8, &prep.partial) {
            return self.drc_block_i8(p, prep.obs_dim, acts, mu, ls);
        }
        let drc = &self.parts.drc;
        let trunk = &drc.trunk;
        let act_dim = usize::from(self.parts.header.act_dim);
        let nb = acts.len().min(B);
        // The block input: the action tail of the first layer's input, per candidate (int8:
        // quantized and centred at the input zero point).
        let mut x = [[0.0f32; B]; MAX_ACT];
        for (j, xj) in x.iter_mut().take(act_dim).enumerate() {
            for (v, a) in xj.iter_mut().zip(acts.iter().take(nb)) {
                let aj = a.get(j).copied().unwrap_or(0.0);
                *v = match prep.partial {
                    Partial::F(_) => aj,
                    Partial::Q(_) => centred(aj, trunk.input_scale, trunk.input_zero),
                };
            }
        }
        let start = match &prep.partial {
            Partial::F(p) => BlockStart::F(fmlp::Start::Partial(p, prep.obs_dim)),
            Partial::Q(p) => BlockStart::Q(qmlp::Start::Partial(p, prep.obs_dim)),
        };
        let mode = self.mode();
        let mut t0: fmlp::Block<B> = [[0.0; B]; MAX_WIDTH];
        let mut t1: fmlp::Block<B> = [[0.0; B]; MAX_WIDTH];
        let mut out = [[0.0f32; B]; MAX_OUT];
        let mut in_t0 = block_net(trunk, mode, pan, start, &x, &mut t0, &mut t1, nb);
        let mut kept = true;
        for (net, dst) in [(&drc.mu, &mut *mu), (&drc.log_sigma, &mut *ls)] {
            if !kept {
                in_t0 = block_net(trunk, mode, pan, start, &x, &mut t0, &mut t1, nb);
            }
            let (t, spare) = if in_t0 {
                (&mut t0, &mut t1)
            } else {
                (&mut t1, &mut t0)
            };
            kept = head_block(net, mode, pan, t, spare, &mut out, nb);
            for (r, row) in out.iter().enumerate() {
                for (lane, d) in row.iter().zip(dst.iter_mut()) {
                    if let Some(o) = d.get_mut(r) {
                        *o = *lane;
                    }
                }
            }
        }
    }
}

impl Bundle<'_> {
    /// [`Bundle::drc_block`] for int8 bundles with the activations kept packed between layers
    /// ([`PACKED_I8`]): two packed buffers (the action tail, then the trunk's ping-pong, then
    /// the trunk output and a head's hidden layer); a head of three or more layers overwrites
    /// the trunk output, which is then recomputed for the next head (same bits).
    #[inline(never)]
    fn drc_block_i8<const B: usize>(
        &self,
        partial: &[i32; MAX_WIDTH],
        obs_dim: usize,
        acts: &[Act],
        mu: &mut [[f32; MAX_OUT]; B],
        ls: &mut [[f32; MAX_OUT]; B],
    ) {
        let drc = &self.parts.drc;
        let trunk = &drc.trunk;
        let act_dim = usize::from(self.parts.header.act_dim);
        let nb = acts.len().min(B);
        let mode = self.mode();
        let start = qmlp::Start::Partial(partial, obs_dim);
        let mut t0 = qmlp::Packed::<B>::new();
        let mut t1 = qmlp::Packed::<B>::new();
        let fill = |t1: &mut qmlp::Packed<B>| {
            for (b, a) in acts.iter().take(nb).enumerate() {
                for (j, aj) in a.iter().take(act_dim).enumerate() {
                    t1.set(j, b, centred_i16(*aj, trunk.input_scale, trunk.input_zero));
                }
            }
        };
        let trunk_into = |t0: &mut qmlp::Packed<B>, t1: &mut qmlp::Packed<B>| {
            fill(t1);
            i8_packed_net(&trunk.layers, mode, start, false, t0, t1, None, nb)
        };
        let mut in_t0 = trunk_into(&mut t0, &mut t1);
        let mut kept = true;
        let mut out = [[0.0f32; B]; MAX_OUT];
        for (net, dst) in [(&drc.mu, &mut *mu), (&drc.log_sigma, &mut *ls)] {
            if !kept {
                in_t0 = trunk_into(&mut t0, &mut t1);
            }
            let (t, spare) = if in_t0 {
                (&mut t0, &mut t1)
            } else {
                (&mut t1, &mut t0)
            };
            i8_packed_net(
                &net.layers,
                mode,
                qmlp::Start::Bias,
                true,
                t,
                spare,
                Some(&mut out),
                nb,
            );
            kept = net.layers.len() <= 2;
            for (r, row) in out.iter().enumerate() {
                for (lane, d) in row.iter().zip(dst.iter_mut()) {
                    if let Some(o) = d.get_mut(r) {
                        *o = *lane;
                    }
                }
            }
        }
    }
}

/// Blocked int8 forward through `layers` on packed activations: the input in `a` (`in_a`) or
/// `b`, each layer writing the other buffer; with `out`, the last layer writes its f32 rows
/// there instead. Returns whether the last packed output is in `a`.
#[allow(clippy::too_many_arguments)]
fn i8_packed_net<const B: usize>(
    layers: &[crate::bundle::Layer<'_>],
    mode: Rounding,
    start: qmlp::Start<'_>,
    mut in_a: bool,
    a: &mut qmlp::Packed<B>,
    b: &mut qmlp::Packed<B>,
    mut out: Option<&mut [[f32; B]; MAX_OUT]>,
    lanes: usize,
) -> bool {
    let n = layers.len();
    for (i, layer) in layers.iter().enumerate() {
        let Some(l) = I8Layer::of(layer) else { break };
        let s = if i == 0 { start } else { qmlp::Start::Bias };
        let (src, dst) = if in_a { (&*a, &mut *b) } else { (&*b, &mut *a) };
        match out.as_deref_mut() {
            Some(o) if i + 1 == n => {
                qmlp::dense_i8_packed(&l, mode, s, src, qmlp::PackedOut::Float(o), lanes);
            }
            _ => {
                qmlp::dense_i8_packed(&l, mode, s, src, qmlp::PackedOut::Packed(dst), lanes);
                in_a = !in_a;
            }
        }
    }
    in_a
}

/// [`centred`] as the i16 the packed int8 kernels take.
#[inline]
fn centred_i16(x: f32, scale: f32, zero: i8) -> i16 {
    i16::from(qmlp::quantize_one(x, scale, zero)) - i16::from(zero)
}

/// A DRC head over a block: its input `t` (the trunk output), hidden layers in `spare` (and,
/// from the third layer on, in `t`), the last layer (at most `MAX_OUT` outputs) in `out`.
/// Returns whether `t` still holds the trunk output.
fn head_block<const B: usize>(
    net: &Network<'_>,
    mode: Rounding,
    pan: Option<&F32Panels<'_>>,
    t: &mut [[f32; B]],
    spare: &mut [[f32; B]],
    out: &mut [[f32; B]],
    lanes: usize,
) -> bool {
    let n = net.layers.len();
    let mut in_t = true;
    let mut kept = true;
    for (i, layer) in net.layers.iter().enumerate() {
        let (src, dst): (&[[f32; B]], &mut [[f32; B]]) = match (in_t, i + 1 == n) {
            (true, true) => (&*t, &mut *out),
            (false, true) => (&*spare, &mut *out),
            (true, false) => (&*t, &mut *spare),
            (false, false) => {
                kept = false;
                (&*spare, &mut *t)
            }
        };
        layer_block(layer, mode, pan, BlockStart::Bias, src, dst, lanes);
        in_t = !in_t;
    }
    kept
}

/// Quantize one input and centre it at the zero point, as the int8 block kernels take it.
#[inline]
fn centred(x: f32, scale: f32, zero: i8) -> f32 {
    f32::from(i16::from(qmlp::quantize_one(x, scale, zero)) - i16::from(zero))
}

/// Where a blocked network's first layer starts.
#[derive(Clone, Copy)]
enum BlockStart<'s> {
    Bias,
    F(fmlp::Start<'s>),
    Q(qmlp::Start<'s>),
}

/// Blocked forward through all layers of `net` (either precision). Input in `x`; returns `true`
/// if the output is in `t0`, `false` if in `t1`. Always inlined: it is called twice in
/// `drc_block` (the trunk, and again after a deep head), and as a call the int8 Eval worst
/// case took 5 % longer on the host.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block_net<const B: usize>(
    net: &Network<'_>,
    mode: Rounding,
    pan: Option<&F32Panels<'_>>,
    start: BlockStart<'_>,
    x: &[[f32; B]],
    t0: &mut fmlp::Block<B>,
    t1: &mut fmlp::Block<B>,
    lanes: usize,
) -> bool {
    let mut in_t0 = false;
    for (i, layer) in net.layers.iter().enumerate() {
        let s = if i == 0 { start } else { BlockStart::Bias };
        let (src, dst): (&[[f32; B]], &mut [[f32; B]]) = match (i, in_t0) {
            (0, _) => (x, t0.as_mut_slice()),
            (_, true) => (t0.as_slice(), t1.as_mut_slice()),
            (_, false) => (t1.as_slice(), t0.as_mut_slice()),
        };
        layer_block(layer, mode, pan, s, src, dst, lanes);
        in_t0 = i == 0 || !in_t0;
    }
    in_t0
}

/// One blocked layer of either precision, `src` → `dst`.
#[inline]
fn layer_block<const B: usize>(
    layer: &crate::bundle::Layer<'_>,
    mode: Rounding,
    pan: Option<&F32Panels<'_>>,
    start: BlockStart<'_>,
    src: &[[f32; B]],
    dst: &mut [[f32; B]],
    lanes: usize,
) {
    if let Some(l) = F32Layer::of(layer) {
        let fs = match start {
            BlockStart::F(f) => f,
            _ => fmlp::Start::Bias,
        };
        let panel = pan.and_then(|p| p.for_weights(l.w));
        fmlp::dense_f32_block_panel(&l, panel, fs, src, dst);
    } else if let Some(l) = I8Layer::of(layer) {
        let qs = match start {
            BlockStart::Q(q) => q,
            _ => qmlp::Start::Bias,
        };
        qmlp::dense_i8_block(&l, mode, qs, src, dst, lanes);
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
