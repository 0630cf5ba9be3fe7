//! Means and 95 % confidence intervals over seeds (the experiment tables and bands).
//!
//! The interval of `n` values is `mean ± t(0.975; n − 1) · s / √n`, with `s` the sample standard
//! deviation (n − 1 in the denominator) and `t` Student's t quantile with n − 1 degrees of freedom.
//! With one value there is no interval (`half_width` is `None`, printed "–"). The quantile is
//! computed, not tabulated: the t CDF through the regularised incomplete beta function
//! (continued fraction, Numerical Recipes §6.4), inverted by bisection.

/// Mean and 95 % confidence half-width of a sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanCi {
    /// Number of values.
    pub n: usize,
    /// Sample mean.
    pub mean: f64,
    /// `t(0.975; n − 1) · s / √n`; `None` when `n < 2`.
    pub half_width: Option<f64>,
}

impl MeanCi {
    /// The interval's ends `(mean − h, mean + h)`; `(mean, mean)` without an interval.
    pub fn bounds(&self) -> (f64, f64) {
        let h = self.half_width.unwrap_or(0.0);
        (self.mean - h, self.mean + h)
    }

    /// `"mean ± half"` with `decimals` digits after the point; `"mean ± –"` for a single value.
    pub fn display(&self, decimals: usize) -> String {
        match self.half_width {
            Some(h) => format!("{:.*} ± {:.*}", decimals, self.mean, decimals, h),
            None => format!("{:.*} ± –", decimals, self.mean),
        }
    }
}

/// Nearest-rank quantile `p` (percent) of the sorted values: element `⌈n·p/100⌉` (1-based, at
/// least the first); the type's default for no values.
pub fn nearest_rank<T: Copy + Default>(sorted: &[T], p: f64) -> T {
    let n = sorted.len();
    if n == 0 {
        return T::default();
    }
    let i = ((n as f64 * p / 100.0).ceil() as usize).clamp(1, n) - 1;
    sorted[i]
}

/// Mean and 95 % Student-t confidence interval of `xs`; `None` when `xs` is empty.
pub fn mean_ci95(xs: &[f64]) -> Option<MeanCi> {
    mean_ci(xs, 0.95)
}

/// Mean and two-sided `level` (e.g. 0.95) Student-t confidence interval of `xs`; `None` when
/// `xs` is empty.
pub fn mean_ci(xs: &[f64], level: f64) -> Option<MeanCi> {
    let n = xs.len();
    if n == 0 {
        return None;
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let half_width = (n >= 2).then(|| {
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let t = t_quantile(0.5 + level / 2.0, (n - 1) as f64);
        t * (var / n as f64).sqrt()
    });
    Some(MeanCi {
        n,
        mean,
        half_width,
    })
}

/// Student's t CDF `P(T ≤ t)` with `dof` degrees of freedom (`dof > 0`).
pub fn t_cdf(t: f64, dof: f64) -> f64 {
    let x = dof / (dof + t * t);
    let tail = 0.5 * beta_inc(dof / 2.0, 0.5, x);
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// Student's t quantile: the `t` with `P(T ≤ t) = p`, for `0 < p < 1` and `dof > 0`.
pub fn t_quantile(p: f64, dof: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0 && dof > 0.0, "t_quantile({p}, {dof})");
    if p < 0.5 {
        return -t_quantile(1.0 - p, dof);
    }
    let mut hi = 1.0;
    while t_cdf(hi, dof) < p {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if t_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-15 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The regularised incomplete beta function `I_x(a, b)`.
fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front =
        libm::lgamma(a + b) - libm::lgamma(a) - libm::lgamma(b) + a * x.ln() + b * (1.0 - x).ln();
    let front = ln_front.exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// Continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let clamp = |v: f64| if v.abs() < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / clamp(1.0 - qab * x / qap);
    let mut h = d;
    for m in 1..=500 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / clamp(1.0 + aa * d);
        c = clamp(1.0 + aa / c);
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / clamp(1.0 + aa * d);
        c = clamp(1.0 + aa / c);
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_printed_table() {
        // t(0.975; ν) from any statistics table (here to 6 digits).
        for (dof, t) in [
            (1.0, 12.706205),
            (2.0, 4.302653),
            (3.0, 3.182446),
            (4.0, 2.776445),
            (9.0, 2.262157),
            (30.0, 2.042272),
            (1000.0, 1.962339),
        ] {
            let q = t_quantile(0.975, dof);
            assert!((q - t).abs() < 1e-5, "dof {dof}: {q} vs {t}");
        }
        assert!((t_quantile(0.995, 4.0) - 4.604095).abs() < 1e-5);
        assert!((t_quantile(0.025, 4.0) + 2.776445).abs() < 1e-5);
        assert!((t_cdf(0.0, 7.0) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn interval_of_a_hand_computed_sample() {
        // 1, 2, 3, 4, 5: mean 3, s² = (4 + 1 + 0 + 1 + 4) / 4 = 2.5, s / √5 = √0.5 = 0.707107,
        // t(0.975; 4) = 2.776445 → half-width 1.963243.
        let ci = mean_ci95(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        assert_eq!((ci.n, ci.mean), (5, 3.0));
        assert!((ci.half_width.unwrap() - 1.963243).abs() < 1e-6, "{ci:?}");
        assert_eq!(ci.display(2), "3.00 ± 1.96");
        // Two seeds, 2 and 4: mean 3, s = √2, s / √2 = 1, t(0.975; 1) = 12.706205.
        let ci = mean_ci95(&[2.0, 4.0]).unwrap();
        assert!((ci.half_width.unwrap() - 12.706205).abs() < 1e-6);
        // Equal values: zero width.
        assert_eq!(mean_ci95(&[7.0; 3]).unwrap().half_width, Some(0.0));
    }

    #[test]
    fn one_value_has_no_interval_and_none_has_no_mean() {
        let ci = mean_ci95(&[4.26]).unwrap();
        assert_eq!((ci.n, ci.mean, ci.half_width), (1, 4.26, None));
        assert_eq!(ci.display(1), "4.3 ± –");
        assert_eq!(ci.bounds(), (4.26, 4.26));
        assert_eq!(mean_ci95(&[]), None);
    }
}
