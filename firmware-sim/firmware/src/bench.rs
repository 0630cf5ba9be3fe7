//! Bench jobs: a deterministic stream of (observation, proposed action) pairs for a bundle, run
//! through `z_beta` and `filter` with a caller-supplied instruction counter. The Cortex-M4 build
//! runs it under QEMU and prints each [`Record`]; the host runs the same function and the cross
//! test compares the decisions bit for bit.
//!
//! Job payload (little-endian): `count: u32`, `flags: u32` (bit 0: also run the main policy;
//! bit 1: explicit inputs follow), `seed: u64`, then, with bit 1, `count` records of
//! `obs_dim + act_dim` f32 (observation, proposed action), e.g. the frames of a SIL run.
//! Without bit 1 the inputs are drawn with xorshift64* from `seed`: observations `mean + std·u`,
//! `u` uniform in `[-2, 2)`; proposed actions uniform in `[act_low, act_high]`.

use shield_core::{Bundle, Decision, FilterError, Mode, MAX_ACT, MAX_OBS};

use crate::control::{ActionSource, Firmware, FirmwareConfig, MainSource, SensorFrame, StepInput};

/// Control period the bench's firmware steps assume (60 Hz, the budget).
pub const PERIOD_US: u64 = 16_667;

/// Length of a job header (the payload without explicit inputs).
pub const JOB_LEN: usize = 16;

/// A bench job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Job {
    /// Number of input pairs.
    pub count: u32,
    /// Also time the main policy π (when the bundle has one).
    pub with_main: bool,
    /// Seed of the input stream.
    pub seed: u64,
    /// Explicit inputs follow the header (instead of the seeded stream).
    pub explicit: bool,
}

impl Job {
    /// The 16 payload bytes.
    pub fn encode(&self) -> [u8; JOB_LEN] {
        let mut out = [0u8; JOB_LEN];
        let parts = [
            self.count.to_le_bytes(),
            (u32::from(self.with_main) | (u32::from(self.explicit) << 1)).to_le_bytes(),
        ];
        for (dst, src) in out.chunks_exact_mut(4).zip(parts.iter()) {
            dst.copy_from_slice(src);
        }
        if let Some(dst) = out.get_mut(8..16) {
            dst.copy_from_slice(&self.seed.to_le_bytes());
        }
        out
    }

    /// Decode a payload into the job and its explicit input bytes (empty without bit 1);
    /// `None` if shorter than [`JOB_LEN`], or if a seeded job has trailing bytes.
    pub fn decode(bytes: &[u8]) -> Option<(Job, &[u8])> {
        let (head, rest) = bytes.split_at_checked(JOB_LEN)?;
        let b: &[u8; JOB_LEN] = head.try_into().ok()?;
        let [c0, c1, c2, c3, f0, f1, f2, f3, s @ ..] = *b;
        let flags = u32::from_le_bytes([f0, f1, f2, f3]);
        let job = Job {
            count: u32::from_le_bytes([c0, c1, c2, c3]),
            with_main: flags & 1 != 0,
            seed: u64::from_le_bytes(s),
            explicit: flags & 2 != 0,
        };
        if !job.explicit && !rest.is_empty() {
            return None;
        }
        Some((job, rest))
    }
}

/// xorshift64* (Vigna 2016): tiny, no_std, the same stream on every platform.
#[derive(Clone, Copy, Debug)]
pub struct XorShift64Star(u64);

impl XorShift64Star {
    /// A generator from `seed` (a zero seed is replaced, xorshift must not start at 0).
    pub fn new(seed: u64) -> Self {
        XorShift64Star(if seed == 0 {
            0x9E37_79B9_7F4A_7C15
        } else {
            seed
        })
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `[0, 1)` from the top 24 bits (exact in f32).
    pub fn next_unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
    }
}

/// One bench input and what came out of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record {
    /// Index in the job.
    pub index: u32,
    /// `z_beta(obs, proposed)`.
    pub z_beta: Result<f32, FilterError>,
    /// `filter(obs, proposed, Eval)`.
    pub decision: Result<Decision, FilterError>,
    /// Instructions for `z_beta` (0 where there is no counter).
    pub insns_z_beta: u64,
    /// Instructions for `filter`.
    pub insns_filter: u64,
    /// Instructions for the main policy (0 when not timed).
    pub insns_main: u64,
    /// A whole firmware control step on the same observation (`Firmware::step`: checks, π or
    /// the proposal, filter): the command.
    pub step_action: [f32; MAX_ACT],
    /// Which path produced the step's command.
    pub step_source: ActionSource,
    /// Instructions for the whole control step.
    pub insns_step: u64,
}

/// Proposes a fixed action (the bench's proposal when the job does not run π).
struct Proposal<'p>(&'p [f32]);

impl crate::control::Controller for Proposal<'_> {
    fn act(&mut self, _obs: &[f32], out: &mut [f32]) {
        for (o, a) in out.iter_mut().zip(self.0) {
            *o = *a;
        }
    }
}

/// Input `index` of an explicit job: `obs_dim + act_dim` LE f32 per record; `false` past the end.
fn explicit_input(inputs: &[u8], index: usize, obs: &mut [f32], act: &mut [f32]) -> bool {
    let n = obs.len() + act.len();
    let Some(rec) = inputs.get(index * n * 4..(index + 1) * n * 4) else {
        return false;
    };
    for (v, b) in obs
        .iter_mut()
        .chain(act.iter_mut())
        .zip(rec.chunks_exact(4))
    {
        *v = f32::from_le_bytes([
            b.first().copied().unwrap_or(0),
            b.get(1).copied().unwrap_or(0),
            b.get(2).copied().unwrap_or(0),
            b.get(3).copied().unwrap_or(0),
        ]);
    }
    true
}

/// Input of a seeded job: observation `mean + std·u`, `u` uniform in `[-2, 2)`; action uniform
/// in the bounds.
fn seeded_input(
    rng: &mut XorShift64Star,
    h: &shield_core::Header,
    obs: &mut [f32; MAX_OBS],
    act: &mut [f32; MAX_ACT],
    obs_dim: usize,
    act_dim: usize,
) {
    for (j, o) in obs.iter_mut().take(obs_dim).enumerate() {
        let mean = h.obs_mean.get(j).copied().unwrap_or(0.0);
        let std = h.obs_std.get(j).copied().unwrap_or(1.0);
        *o = mean + std * (4.0 * rng.next_unit() - 2.0);
    }
    for (j, a) in act.iter_mut().take(act_dim).enumerate() {
        let lo = h.act_low.get(j).copied().unwrap_or(-1.0);
        let hi = h.act_high.get(j).copied().unwrap_or(1.0);
        *a = lo + (hi - lo) * rng.next_unit();
    }
}

/// Run `job` on `bundle` (`inputs`: the explicit input bytes of an explicit job); `counter()`
/// returns a running instruction count; `sink` gets each record.
///
/// Never inlined, so its locals (the firmware state, one record) are not merged into the
/// caller's frame (the Cortex-M4 entry point, which lives for the whole run).
#[inline(never)]
pub fn run(
    bundle: &Bundle<'_>,
    job: &Job,
    inputs: &[u8],
    counter: &mut dyn FnMut() -> u64,
    sink: &mut dyn FnMut(&Record),
) {
    let h = bundle.header();
    let obs_dim = usize::from(h.obs_dim).min(MAX_OBS);
    let act_dim = usize::from(h.act_dim).min(MAX_ACT);
    let mut rng = XorShift64Star::new(job.seed);
    let mut obs = [0.0f32; MAX_OBS];
    let mut act = [0.0f32; MAX_ACT];
    let mut main_out = [0.0f32; MAX_ACT];
    let mut cfg = FirmwareConfig::for_period(PERIOD_US);
    // Seeded jobs draw each frame at random: a v2 bundle's plausibility checks would refuse them
    // and the step would never reach the filter it is meant to time. Explicit jobs (replayed
    // episodes) keep the policy.
    cfg.fault_policy = job.explicit;
    let mut firmware = Firmware::new(bundle, cfg);
    for index in 0..job.count {
        if job.explicit {
            let (o, a) = (
                obs.get_mut(..obs_dim).unwrap_or(&mut []),
                act.get_mut(..act_dim).unwrap_or(&mut []),
            );
            if !explicit_input(inputs, index as usize, o, a) {
                return;
            }
        } else {
            seeded_input(&mut rng, h, &mut obs, &mut act, obs_dim, act_dim);
        }
        let o = obs.get(..obs_dim).unwrap_or(&[]);
        let a = act.get(..act_dim).unwrap_or(&[]);
        let mut insns_main = 0;
        if job.with_main && bundle.has_main_policy() {
            let t = counter();
            let _ = bundle.main_action(o, main_out.get_mut(..act_dim).unwrap_or(&mut []));
            insns_main = counter().saturating_sub(t);
        }
        let t = counter();
        let z_beta = bundle.z_beta(o, a);
        let insns_z_beta = counter().saturating_sub(t);
        let t = counter();
        let decision = bundle.filter(o, a, Mode::Eval);
        let insns_filter = counter().saturating_sub(t);
        let input = StepInput {
            now_us: u64::from(index) * PERIOD_US,
            frame: SensorFrame {
                timestamp_us: u64::from(index) * PERIOD_US,
                obs: o,
            },
            applied: None,
        };
        let with_policy = job.with_main && bundle.has_main_policy();
        let mut proposal = Proposal(a);
        let source = if with_policy {
            MainSource::Policy
        } else {
            MainSource::External(&mut proposal)
        };
        let t = counter();
        let cmd = firmware.step(&input, source);
        let insns_step = counter().saturating_sub(t);
        emit(
            sink,
            &Record {
                index,
                z_beta,
                decision,
                insns_z_beta,
                insns_filter,
                insns_main,
                step_action: cmd.action,
                step_source: cmd.source,
                insns_step,
            },
        );
    }
}

/// Hand a record to the sink. Never inlined: the sink (on the Cortex-M4, a line formatter with
/// its own buffers) then gets its own stack frame instead of enlarging `run`'s, which stays
/// allocated under every filter call.
#[inline(never)]
fn emit(sink: &mut dyn FnMut(&Record), record: &Record) {
    sink(record);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_round_trip() {
        let job = Job {
            count: 17,
            with_main: true,
            seed: 0x0123_4567_89AB_CDEF,
            explicit: false,
        };
        assert_eq!(Job::decode(&job.encode()), Some((job, &[][..])));
        assert_eq!(Job::decode(&[0; 15]), None);
        let mut long = job.encode().to_vec();
        long.push(0);
        assert_eq!(Job::decode(&long), None, "a seeded job with trailing bytes");
        let explicit = Job {
            explicit: true,
            ..job
        };
        let mut bytes = explicit.encode().to_vec();
        bytes.extend_from_slice(&1.5f32.to_le_bytes());
        assert_eq!(
            Job::decode(&bytes),
            Some((explicit, &1.5f32.to_le_bytes()[..]))
        );
    }

    #[test]
    fn xorshift_is_the_reference_stream() {
        // First outputs of xorshift64* from seed 1 (Vigna's reference constants).
        let mut r = XorShift64Star::new(1);
        assert_eq!(r.next_u64(), 0x47E4_CE4B_896C_DD1D);
        let u = r.next_unit();
        assert!((0.0..1.0).contains(&u));
    }
}
