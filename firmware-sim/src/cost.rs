//! Cost of a control step in multiply-accumulates (MACs), read from the bundle's layer shapes, and
//! the budget it is held against: the task's control period on a 168 MHz Cortex-M4.

use shield_core::{Bundle, Network};
use shield_firmware::control::{ActionSource, Command};

/// Clock of the target microcontroller (STM32F4-class Cortex-M4).
pub const MCU_HZ: f64 = 168e6;
/// Issue 5 target: worst-case instructions per control step (half of the 60 Hz budget at 168 MHz).
pub const TARGET_INSNS_PER_STEP: u64 = 1_400_000;
/// A step over this factor of its budget counts as an overrun (long step).
pub const OVERRUN_FACTOR: f64 = 1.2;

/// MACs of one forward pass of `net` (`Σ n_in·n_out`).
pub fn network_macs(net: &Network<'_>) -> u64 {
    net.layers
        .iter()
        .map(|l| u64::from(l.n_in) * u64::from(l.n_out))
        .sum()
}

/// MAC figures of a bundle (shield-core's own counts, plus the main policy's shape).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BundleCost {
    /// One `z_beta` evaluation from scratch: DRC trunk + μ head + log-σ head.
    pub z_beta: u64,
    /// One further line-search candidate with the first layer's observation part reused.
    pub candidate_reused: u64,
    /// One shield-policy pass `π_h(obs)`.
    pub shield: u64,
    /// One main-policy pass `π(obs)` (0 without a main policy).
    pub main: u64,
    /// Worst-case Eval filter: `π_h` and all `N + 1` candidates (first layer reused).
    pub filter_worst: u64,
}

impl BundleCost {
    /// Figures of `bundle`.
    pub fn of(bundle: &Bundle<'_>) -> Self {
        BundleCost {
            z_beta: u64::from(bundle.macs_per_z_beta()),
            candidate_reused: u64::from(bundle.macs_per_candidate_reused()),
            shield: u64::from(bundle.macs_per_policy()),
            main: bundle.parts().main.as_ref().map_or(0, network_macs),
            filter_worst: u64::from(bundle.macs_per_eval_worst()),
        }
    }

    /// Worst case of one control step: π (if it runs in the firmware) plus the worst filter.
    pub fn worst_step(&self, with_main: bool) -> u64 {
        (if with_main { self.main } else { 0 }) + self.filter_worst
    }

    /// MACs of the step that produced `cmd` (`with_main`: π ran inside the firmware).
    pub fn step(&self, cmd: &Command, with_main: bool) -> u64 {
        let main = if with_main && cmd.proposed.is_some() {
            self.main
        } else {
            0
        };
        let filter = match (&cmd.decision, cmd.source) {
            // The proposal passed at once: one certificate from scratch.
            (Some(d), _) if d.candidates <= 1 && !d.intervened => self.z_beta,
            // A line search: the shared first-layer part, each candidate, and π_h.
            (Some(d), _) => {
                (self.z_beta - self.candidate_reused)
                    + u64::from(d.candidates.max(1)) * self.candidate_reused
                    + self.shield
            }
            (None, ActionSource::FailSafeShield) => self.shield,
            (None, _) => 0,
        };
        main + filter
    }
}

/// Cortex-M4 instructions of an f32 control step of `macs` multiply-accumulates, estimated from
/// the QEMU measurements (`tests/tests/cortex_m4.rs`, README): a straight line through the
/// worst-case steps of the hidden-64 (150 592 MACs, 594 480 instructions) and hidden-256
/// (2 322 688 MACs, 7 093 480 instructions) synthetic bundles. An estimate for the report only;
/// the measured figures come from the firmware under QEMU.
pub fn estimated_m4_insns(macs: u64) -> u64 {
    if macs == 0 {
        return 0;
    }
    let slope = (7_093_480.0 - 594_480.0) / (2_322_688.0 - 150_592.0);
    (594_480.0 + slope * (macs as f64 - 150_592.0))
        .max(0.0)
        .round() as u64
}

/// Budget of one control step of period `dt` seconds, in cycles at [`MCU_HZ`].
pub fn budget_cycles(dt: f64) -> u64 {
    (MCU_HZ * dt).round() as u64
}
