//! CPO's step (Achiam et al. 2017, "Constrained Policy Optimization", eq. 10–13 and section 6.2,
//! in the case analysis of the authors' released implementation): the solution of
//! `max_x gᵀx` s.t. `c + bᵀx ≤ 0`, `½ xᵀHx ≤ δ` through its dual, from
//! `q = gᵀH⁻¹g`, `r = gᵀH⁻¹b`, `s = bᵀH⁻¹b`, the constraint value `c = J_c − d` and the trust
//! region `δ`. The step is `x = (H⁻¹g − ν·H⁻¹b)/λ`; when no point of the trust region is
//! feasible, the recovery step `x = −√(2δ/s)·H⁻¹b` (eq. 14) is taken instead.

/// The dual solution: `x = coef_g·H⁻¹g + coef_b·H⁻¹b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CpoStep {
    /// Coefficient of `H⁻¹g`.
    pub coef_g: f64,
    /// Coefficient of `H⁻¹b`.
    pub coef_b: f64,
    /// Whether the trust region holds a feasible point (else the recovery step).
    pub feasible: bool,
    /// Whether the whole trust region is feasible (the plain trust-region step).
    pub unconstrained: bool,
}

const EPS: f64 = 1e-8;

/// Solve CPO's dual for `q, r, s, c, δ` (see the module doc).
pub fn cpo_step(q: f64, r: f64, s: f64, c: f64, delta: f64) -> CpoStep {
    let trpo = |feasible| CpoStep {
        coef_g: (2.0 * delta / q.max(EPS)).sqrt(),
        coef_b: 0.0,
        feasible,
        unconstrained: true,
    };
    if s <= EPS {
        // no cost gradient: the constraint holds everywhere or nowhere
        return if c < 0.0 {
            trpo(true)
        } else {
            CpoStep {
                coef_g: 0.0,
                coef_b: 0.0,
                feasible: false,
                unconstrained: false,
            }
        };
    }
    let a = q - r * r / s;
    let b = 2.0 * delta - c * c / s;
    if c < 0.0 && b < 0.0 {
        return trpo(true); // every point of the trust region satisfies the constraint
    }
    if c >= 0.0 && b < 0.0 {
        return CpoStep {
            coef_g: 0.0,
            coef_b: -(2.0 * delta / s).sqrt(),
            feasible: false,
            unconstrained: false,
        };
    }
    // Part of the trust region is feasible: minimise the dual
    // d(λ, ν) = ‖g − νb‖²_{H⁻¹}/(2λ) − νc + λδ, whose ν-minimiser is ν = max(0, r + λc)/s. Where
    // ν > 0 it is d_a(λ) = ½(A/λ + Bλ) − rc/s, where ν = 0 d_b(λ) = ½(q/λ + 2δλ); ν > 0 exactly
    // when λ lies on the far side of −r/c (above it for c > 0, below it for c < 0).
    let mid = (-r / c).max(0.0);
    let (range_a, range_b) = if c > 0.0 {
        ((mid, f64::INFINITY), (0.0, mid))
    } else {
        ((0.0, mid), (mid, f64::INFINITY))
    };
    let proj = |x: f64, (lo, hi): (f64, f64)| x.min(hi).max(lo);
    let lam_a = proj((a / b).max(0.0).sqrt(), range_a);
    let lam_b = proj((q / (2.0 * delta)).sqrt(), range_b);
    let d_a = 0.5 * (a / lam_a.max(EPS) + b * lam_a) - r * c / s;
    let d_b = 0.5 * (q / lam_b.max(EPS) + 2.0 * delta * lam_b);
    let lam = if d_a <= d_b { lam_a } else { lam_b }.max(EPS);
    let nu = (r + lam * c).max(0.0) / s;
    CpoStep {
        coef_g: 1.0 / lam,
        coef_b: -nu / lam,
        feasible: true,
        unconstrained: false,
    }
}

/// Conjugate gradient: `x ≈ H⁻¹·g` in `iters` steps from the Hessian-vector product `hvp`.
pub fn conjugate_gradient(
    hvp: &mut dyn FnMut(&[f64]) -> Vec<f64>,
    g: &[f64],
    iters: usize,
) -> Vec<f64> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut x = vec![0.0; g.len()];
    let mut r = g.to_vec();
    let mut p = g.to_vec();
    let mut rr = dot(&r, &r);
    for _ in 0..iters {
        if rr < 1e-20 {
            break;
        }
        let hp = hvp(&p);
        let alpha = rr / dot(&p, &hp).max(EPS);
        for i in 0..x.len() {
            x[i] += alpha * p[i];
            r[i] -= alpha * hp[i];
        }
        let rr_new = dot(&r, &r);
        for i in 0..p.len() {
            p[i] = r[i] + rr_new / rr * p[i];
        }
        rr = rr_new;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against brute force on 200 seeded random problems in two dimensions (`H = I`,
    /// `δ = ½`: the unit disc): the step is feasible and within 1e-2 of the best feasible
    /// point of a polar grid; where nothing is feasible it is the recovery step.
    #[test]
    fn the_step_solves_random_two_dimensional_problems() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut solved = 0;
        for _ in 0..200 {
            let mut draw = || rng.random_range(-1.5f64..1.5);
            let (g, b, c) = ([draw(), draw()], [draw(), draw()], 0.5 * draw());
            let dot = |u: [f64; 2], v: [f64; 2]| u[0] * v[0] + u[1] * v[1];
            let st = cpo_step(dot(g, g), dot(g, b), dot(b, b), c, 0.5);
            let x = [
                st.coef_g * g[0] + st.coef_b * b[0],
                st.coef_g * g[1] + st.coef_b * b[1],
            ];
            let mut best: Option<f64> = None;
            for i in 0..720 {
                let th = std::f64::consts::TAU * f64::from(i) / 720.0;
                for k in 0..=40 {
                    let rad = f64::from(k) / 40.0;
                    let p = [rad * th.cos(), rad * th.sin()];
                    if c + dot(b, p) <= 0.0 {
                        best = Some(best.map_or(dot(g, p), |v: f64| v.max(dot(g, p))));
                    }
                }
            }
            match best {
                Some(v) => {
                    assert!(st.feasible, "g {g:?} b {b:?} c {c}");
                    assert!(c + dot(b, x) <= 1e-6 && dot(x, x) <= 1.0 + 1e-6, "x {x:?}");
                    assert!(dot(g, x) >= v - 1e-2, "{} vs {v}", dot(g, x));
                    solved += 1;
                }
                None => assert!(!st.feasible && st.coef_g == 0.0),
            }
        }
        assert!(solved > 150);
    }

    #[test]
    fn conjugate_gradient_solves_a_small_spd_system() {
        // H = [[4, 1], [1, 3]], g = [1, 2]: x = [1/11, 7/11]
        let mut hvp = |v: &[f64]| vec![4.0 * v[0] + v[1], v[0] + 3.0 * v[1]];
        let x = conjugate_gradient(&mut hvp, &[1.0, 2.0], 10);
        assert!((x[0] - 1.0 / 11.0).abs() < 1e-9 && (x[1] - 7.0 / 11.0).abs() < 1e-9);
    }
}
