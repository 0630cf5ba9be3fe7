//! Safety-Gym's pseudo-lidar: one reading per object in the bin of its bearing (robot frame),
//! `max`-combined, with aliasing into the two neighbouring bins by the bearing's fraction of the bin.

use core::f64::consts::TAU;

/// How a distance becomes a reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LidarKind {
    /// `exp(−gain·dist)` (Safety-Gym's default, gain 1; the paper's tasks).
    Exp {
        /// Gain on the distance.
        gain: f64,
    },
    /// `max(0, max_dist − dist) / max_dist` (Safety-Gymnasium Goal levels, `lidar_max_dist = 3`).
    Linear {
        /// Range (m).
        max_dist: f64,
    },
}

impl LidarKind {
    /// Reading for an object at `dist` metres.
    pub fn reading(self, dist: f64) -> f64 {
        match self {
            LidarKind::Exp { gain } => libm::exp(-gain * dist),
            LidarKind::Linear { max_dist } => (max_dist - dist).max(0.0) / max_dist,
        }
    }

    /// The distance a reading stands for (the inverse of [`LidarKind::reading`]); `None` for a
    /// reading that is not finite or outside `(0, 1]`. A linear lidar's 0 ("nothing in range")
    /// gives its range, a lower bound of the distance (so `h` computed from it is never below
    /// the true one).
    pub fn distance(self, reading: f64) -> Option<f64> {
        if !reading.is_finite() || !(0.0..=1.0).contains(&reading) {
            return None;
        }
        match self {
            LidarKind::Exp { gain } if reading > 0.0 => Some(-libm::log(reading) / gain),
            LidarKind::Exp { .. } => None,
            LidarKind::Linear { max_dist } => Some(max_dist * (1.0 - reading)),
        }
    }
}

/// Fill `out` (one value per bin) with the pseudo-lidar of `objects` given as `(dx, dy)` offsets in the
/// robot frame (x forward). Bin `b` covers bearings `[b, b+1)·2π/n`, bearing measured counter-clockwise
/// from the robot's x axis in `[0, 2π)`.
pub fn pseudo_lidar(objects: &[[f64; 2]], kind: LidarKind, out: &mut [f64]) {
    let n = out.len();
    out.fill(0.0);
    if n == 0 {
        return;
    }
    let bin_size = TAU / n as f64;
    for &[dx, dy] in objects {
        let dist = (dx * dx + dy * dy).sqrt();
        let angle = libm::atan2(dy, dx).rem_euclid(TAU);
        // rem_euclid can round up to exactly 2π; min keeps the bin in range.
        let bin = ((angle / bin_size) as usize).min(n - 1);
        let s = kind.reading(dist);
        out[bin] = out[bin].max(s);
        let alias = (angle - bin as f64 * bin_size) / bin_size;
        let plus = (bin + 1) % n;
        let minus = (bin + n - 1) % n;
        out[plus] = out[plus].max(alias * s);
        out[minus] = out[minus].max((1.0 - alias) * s);
    }
}
