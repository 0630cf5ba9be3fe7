//! Operations over sets of parameter tensors: copy, Polyak averaging, global gradient-norm clipping.
//!
//! A "set" is a list of flat tensors (`&[&[f32]]`), e.g. [`Mlp::params`](super::Mlp::params) of several
//! networks concatenated, so that a DRC made of a trunk and two heads clips its global norm as one.

/// Copies `source` into `target` tensor by tensor.
///
/// # Panics
/// If the tensor counts or lengths differ.
pub fn copy_params(target: &mut [&mut [f32]], source: &[&[f32]]) {
    check_shapes(target, source, "copy_params");
    for (t, s) in target.iter_mut().zip(source) {
        t.copy_from_slice(s);
    }
}

/// Polyak averaging, `target ← (1 − tau)·target + tau·source`, as in SAC's target networks.
///
/// # Panics
/// If the tensor counts or lengths differ.
pub fn polyak_update(target: &mut [&mut [f32]], source: &[&[f32]], tau: f32) {
    check_shapes(target, source, "polyak_update");
    let keep = 1.0 - tau;
    for (t, s) in target.iter_mut().zip(source) {
        t.iter_mut()
            .zip(*s)
            .for_each(|(t, &s)| *t = keep * *t + tau * s);
    }
}

/// Scales the gradients so that their global L2 norm is at most `max_norm`, as
/// `torch.nn.utils.clip_grad_norm_` does (scale `max_norm / (norm + 1e-6)`, applied only when below 1).
/// Returns the norm before clipping. The sum of squares is taken in f64.
pub fn clip_grad_norm(grads: &mut [&mut [f32]], max_norm: f32) -> f32 {
    let sq: f64 = grads.iter().map(|g| sum_squares(g)).sum();
    let norm = sq.sqrt();
    let coef = f64::from(max_norm) / (norm + 1e-6);
    if coef < 1.0 {
        let coef = coef as f32;
        grads
            .iter_mut()
            .for_each(|g| g.iter_mut().for_each(|g| *g *= coef));
    }
    norm as f32
}

/// Σ x² in f64 with eight running sums: one sum would serialise on the add latency (a tenth of a
/// critic update for 67 k parameters); eight let the loop pipeline and vectorise. Fixed order.
fn sum_squares(x: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = x.chunks_exact(8);
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|&v| f64::from(v) * f64::from(v))
        .sum();
    for c in chunks {
        for l in 0..8 {
            acc[l] += f64::from(c[l]) * f64::from(c[l]);
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// Number of subnormal values (nonzero, below `f32::MIN_POSITIVE` in magnitude) in the tensors;
/// used by the benchmark to show whether a run meets denormals at all.
pub fn count_subnormal<'a>(tensors: impl IntoIterator<Item = &'a [f32]>) -> usize {
    tensors
        .into_iter()
        .map(|t| t.iter().filter(|v| v.is_subnormal()).count())
        .sum()
}

fn check_shapes(target: &[&mut [f32]], source: &[&[f32]], what: &str) {
    assert_eq!(
        target.len(),
        source.len(),
        "{what}: {} target tensors but {} source tensors",
        target.len(),
        source.len()
    );
    for (i, (t, s)) in target.iter().zip(source).enumerate() {
        assert_eq!(t.len(), s.len(), "{what}: tensor {i} lengths differ");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_grad_norm_is_exact() {
        // norm of (3, 4, 12) = 13.
        let mut a = [3.0f32, 4.0];
        let mut b = [12.0f32];
        let norm = clip_grad_norm(&mut [&mut a, &mut b], 6.5);
        assert_eq!(norm, 13.0);
        let coef = (6.5f64 / (13.0 + 1e-6)) as f32;
        assert_eq!(a, [3.0 * coef, 4.0 * coef]);
        assert_eq!(b, [12.0 * coef]);
        // Many elements (the eight-lane path): 100 values of 0.1 and 4 of 0.5 → √(1 + 1) = √2.
        let mut big = vec![0.1f32; 100];
        big.extend([0.5f32; 4]);
        let n = clip_grad_norm(&mut [&mut big], 10.0);
        let want = (100.0 * f64::from(0.1f32).powi(2) + 1.0).sqrt() as f32;
        assert_eq!(n, want);
        // Already small: untouched, norm still reported.
        let mut c = [0.3f32, 0.4];
        assert_eq!(clip_grad_norm(&mut [&mut c], 1.0), 0.5);
        assert_eq!(c, [0.3, 0.4]);
    }

    #[test]
    fn counts_only_subnormals() {
        let t = [0.0f32, 1e-39, -1e-40, f32::MIN_POSITIVE, 1.0];
        assert_eq!(count_subnormal([&t[..], &t[1..2]]), 3);
    }

    #[test]
    #[should_panic(expected = "tensor 0 lengths differ")]
    fn copy_rejects_mismatch() {
        let mut t = [0.0f32; 2];
        copy_params(&mut [&mut t], &[&[1.0]]);
    }
}
