//! Layer bench: the instructions of the dense-layer kernels alone. Every layer of every network
//! of a bundle runs once through shield-core's blocked kernels (`fmlp::dense_f32_block`;
//! `qmlp::dense_i8_packed` on packed activations where the filter keeps them packed, else
//! `qmlp::dense_i8_block`: sums, output stage, packing, exactly what the filter runs per layer)
//! on deterministic inputs, for a block of one and of two candidates, with nothing else in
//! between; the Cortex-M4 build counts each call, and the host compares the outputs through
//! their checksums.
//!
//! Job payload: `seed: u64` (little-endian) of the inputs.

use shield_core::fmlp::{self, F32Layer};
use shield_core::qmlp::{self, I8Layer};
use shield_core::{Bundle, Network};

use crate::bench::XorShift64Star;

/// Length of a layer-bench job.
pub const LAYER_JOB_LEN: usize = 8;

/// One layer run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerRecord {
    /// Network: 0 trunk, 1 μ head, 2 log-σ head, 3 shield policy, 4 main policy.
    pub net: u8,
    /// Layer index in the network.
    pub layer: u8,
    /// Candidates in the block.
    pub lanes: u8,
    /// Input width.
    pub n_in: u16,
    /// Output width.
    pub n_out: u16,
    /// Instructions of the kernel call.
    pub insns: u64,
    /// [`checksum`] of the outputs (channel-major, `lanes` values per channel).
    pub check: u32,
}

impl LayerRecord {
    /// Multiply-accumulates of the call.
    pub fn macs(&self) -> u64 {
        u64::from(self.n_in) * u64::from(self.n_out) * u64::from(self.lanes)
    }
}

/// The seed of a layer-bench payload (`None` unless exactly [`LAYER_JOB_LEN`] bytes).
pub fn decode(payload: &[u8]) -> Option<u64> {
    let b: [u8; LAYER_JOB_LEN] = payload.try_into().ok()?;
    Some(u64::from_le_bytes(b))
}

/// Run every layer of `bundle` for one and two candidates; `counter()` is a running
/// instruction count, `sink` gets each record.
#[inline(never)]
pub fn run(
    bundle: &Bundle<'_>,
    seed: u64,
    counter: &mut dyn FnMut() -> u64,
    sink: &mut dyn FnMut(&LayerRecord),
) {
    let p = bundle.parts();
    let nets: [Option<&Network<'_>>; 5] = [
        Some(&p.drc.trunk),
        Some(&p.drc.mu),
        Some(&p.drc.log_sigma),
        Some(&p.shield),
        p.main.as_ref(),
    ];
    let mut rng = XorShift64Star::new(seed);
    for (id, net) in nets.iter().enumerate() {
        let Some(net) = net else { continue };
        for (li, layer) in net.layers.iter().enumerate() {
            let mut rec = LayerRecord {
                net: id as u8,
                layer: li as u8,
                lanes: 1,
                n_in: layer.n_in,
                n_out: layer.n_out,
                insns: 0,
                check: 0,
            };
            (rec.insns, rec.check) = one::<1>(bundle, layer, &mut rng, counter);
            sink(&rec);
            rec.lanes = 2;
            (rec.insns, rec.check) = one::<2>(bundle, layer, &mut rng, counter);
            sink(&rec);
        }
    }
}

/// One call of the layer's blocked kernel on a block of `B` random inputs: int8 layers take
/// centred activations `q − in_zero` (`q` uniform in `[-128, 127]`), f32 layers values uniform
/// in `[-1, 1)`. Returns the instructions and the outputs' checksum.
#[inline(never)]
fn one<const B: usize>(
    bundle: &Bundle<'_>,
    layer: &shield_core::Layer<'_>,
    rng: &mut XorShift64Star,
    counter: &mut dyn FnMut() -> u64,
) -> (u64, u32) {
    let mut x: fmlp::Block<B> = [[0.0; B]; shield_core::MAX_WIDTH];
    let mut y: fmlp::Block<B> = [[0.0; B]; shield_core::MAX_WIDTH];
    let n_in = usize::from(layer.n_in);
    let zero = I8Layer::of(layer).map(|l| f32::from(l.in_zero));
    for xj in x.iter_mut().take(n_in) {
        for v in xj.iter_mut() {
            *v = match zero {
                Some(z) => f32::from((rng.next_u64() >> 56) as u8 as i8) - z,
                None => 2.0 * rng.next_unit() - 1.0,
            };
        }
    }
    let src = x.get(..n_in).unwrap_or(&[]);
    let mode = bundle.header().rounding;
    if let (true, Some(l)) = (qmlp::KEEP_PACKED, I8Layer::of(layer)) {
        return one_packed(&l, mode, src, counter);
    }
    let t = counter();
    if let Some(l) = F32Layer::of(layer) {
        fmlp::dense_f32_block(&l, fmlp::Start::Bias, src, &mut y);
    } else if let Some(l) = I8Layer::of(layer) {
        qmlp::dense_i8_block(&l, mode, qmlp::Start::Bias, src, &mut y, B);
    }
    let insns = counter().saturating_sub(t);
    (
        insns,
        checksum(y.iter().take(usize::from(layer.n_out)).flatten()),
    )
}

/// [`one`] for an int8 layer where the filter keeps int8 activations packed between layers
/// (`qmlp::KEEP_PACKED`): the input packed before the count starts (the previous layer's output
/// is already packed), then `qmlp::dense_i8_packed` into the next layer's packed input
/// (requantizing layers: the fused layer kernel) or into f32 rows (the dequantizing last
/// layer). The checksum covers the same values as [`one`]'s, the centred int8 outputs as f32.
#[inline(never)]
fn one_packed<const B: usize>(
    l: &I8Layer<'_>,
    mode: shield_core::Rounding,
    src: &[[f32; B]],
    counter: &mut dyn FnMut() -> u64,
) -> (u64, u32) {
    let mut x = qmlp::Packed::<B>::new();
    x.fill_from(src, src.len());
    let mut yq = qmlp::Packed::<B>::new();
    let mut yf: fmlp::Block<B> = [[0.0; B]; shield_core::MAX_WIDTH];
    let requant = matches!(l.out, shield_core::I8Output::Requant { .. });
    let t = counter();
    let out = if requant {
        qmlp::PackedOut::Packed(&mut yq)
    } else {
        qmlp::PackedOut::Float(&mut yf)
    };
    qmlp::dense_i8_packed(l, mode, qmlp::Start::Bias, &x, out, B);
    let insns = counter().saturating_sub(t);
    if requant {
        for (c, yc) in yf.iter_mut().enumerate().take(l.n_out) {
            for (b, v) in yc.iter_mut().enumerate() {
                *v = f32::from(yq.get(c, b));
            }
        }
    }
    (insns, checksum(yf.iter().take(l.n_out).flatten()))
}

/// FNV-1a over the outputs' bit patterns, channel-major (a mismatch check, not a CRC).
pub fn checksum<'a>(values: impl Iterator<Item = &'a f32>) -> u32 {
    values.fold(0x811C_9DC5u32, |h, v| {
        (h ^ v.to_bits()).wrapping_mul(0x0100_0193)
    })
}
