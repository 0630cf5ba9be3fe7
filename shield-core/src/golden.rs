//! Golden vectors: a `no_std` reader, encoder and replayer, so the host tests and the Cortex-M4
//! firmware check the same inputs against the same exact outputs.
//!
//! File layout (little-endian):
//!
//! | size | content |
//! | --- | --- |
//! | 4 | magic `DRPG` |
//! | 2 | version `1` or `2` |
//! | 1, 1 | `obs_dim`, `act_dim` |
//! | 4 | CRC-32 of the bundle the outputs belong to |
//! | 4 | record count `n` |
//! | `n · record_len` | records (below) |
//! | 4 | CRC-32 of everything before |
//!
//! Record: `obs` (f32 × obs_dim), `proposed` (f32 × act_dim), `mode` (u8: 0 Train, 1 Eval),
//! `flags` (u8: bit 0 = `z_beta(obs, proposed)` returned an error), `z_beta(obs, proposed)` bits
//! (u32), then the decision: action bits (u32 × act_dim), `k` bits, `z_beta` bits, `intervened`
//! (u8), `candidates` (u8). Version 2 appends the main policy's action bits (u32 × act_dim; zero
//! with `flags` bit 1 set when `main_action(obs)` returned an error). Both versions are read.

use crate::bundle::{Bundle, MAX_ACT, MAX_OBS};
use crate::crc::crc32;
use crate::error::FilterError;
use crate::filter::{Decision, Mode};
use core::fmt;

/// Magic of a golden file.
pub const GOLDEN_MAGIC: [u8; 4] = *b"DRPG";
/// Golden file version 1: records without the main policy.
pub const GOLDEN_VERSION: u16 = 1;
/// Golden file version 2: version 1's records followed by the main policy's action.
pub const GOLDEN_VERSION_MAIN: u16 = 2;
/// Bytes before the records.
pub const GOLDEN_HEADER_LEN: usize = 16;

/// Bytes of one version-1 record for the given dimensions.
pub const fn record_len(obs_dim: usize, act_dim: usize) -> usize {
    // Saturating so that no argument can overflow (dims are at most 64 and 8 in practice).
    obs_dim
        .saturating_mul(4)
        .saturating_add(act_dim.saturating_mul(8))
        .saturating_add(16)
}

/// Bytes of one record of golden file `version` (2 adds the main action, `4 · act_dim`).
pub const fn record_len_v(version: u16, obs_dim: usize, act_dim: usize) -> usize {
    let v1 = record_len(obs_dim, act_dim);
    if version >= GOLDEN_VERSION_MAIN {
        v1.saturating_add(act_dim.saturating_mul(4))
    } else {
        v1
    }
}

/// The main policy's output as a record holds it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MainOutput {
    /// Not part of the record (version 1 files).
    NotRecorded,
    /// `main_action(obs)` returned an error (no main policy, NaN mean).
    Error,
    /// `main_action(obs)`, first `act_dim` components.
    Action([f32; MAX_ACT]),
}

/// Why a golden file was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoldenError {
    /// Shorter than header + CRC, or the size does not match the record count.
    Size,
    /// Not `DRPG`.
    BadMagic,
    /// Unknown version.
    UnsupportedVersion,
    /// Dimensions out of range.
    Dims,
    /// Stored CRC differs.
    CrcMismatch,
}

impl fmt::Display for GoldenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            GoldenError::Size => "golden file size does not match its record count",
            GoldenError::BadMagic => "not a golden file (magic DRPG)",
            GoldenError::UnsupportedVersion => "unsupported golden file version",
            GoldenError::Dims => "golden file dimensions out of range",
            GoldenError::CrcMismatch => "golden file CRC mismatch: corrupted",
        })
    }
}

/// One input and its exact outputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoldenRecord {
    /// Raw observation (first `obs_dim`).
    pub obs: [f32; MAX_OBS],
    /// Proposed action (first `act_dim`).
    pub proposed: [f32; MAX_ACT],
    /// Filter mode.
    pub mode: Mode,
    /// `z_beta(obs, proposed)` bits, or `None` when it returned an error.
    pub z_beta: Option<u32>,
    /// The filter's decision.
    pub decision: Decision,
    /// The main policy's action on `obs` (version 2).
    pub main: MainOutput,
}

/// Which output of a record differed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mismatch {
    /// `z_beta(obs, proposed)`: expected and found bits (`None` = error).
    ZBeta(Option<u32>, Option<u32>),
    /// Decision action component: index, expected bits, found bits.
    Action(u8, u32, u32),
    /// Decision `k` bits.
    K(u32, u32),
    /// Decision `z_beta` bits.
    DecisionZBeta(u32, u32),
    /// `intervened` or `candidates` differ.
    Flags,
    /// Main policy action component: index, expected and found bits (`None` = error; index 0
    /// when one side is an error).
    Main(u8, Option<u32>, Option<u32>),
    /// The filter returned an error.
    Error(FilterError),
}

impl GoldenRecord {
    /// Compute a record's outputs with `bundle` (the generator and the replayer both use this).
    ///
    /// # Errors
    /// The filter's error for invalid inputs (golden inputs are always valid observations).
    pub fn compute(
        bundle: &Bundle<'_>,
        obs: &[f32],
        proposed: &[f32],
        mode: Mode,
    ) -> Result<GoldenRecord, FilterError> {
        let mut o = [0.0f32; MAX_OBS];
        let mut p = [0.0f32; MAX_ACT];
        for (d, s) in o.iter_mut().zip(obs) {
            *d = *s;
        }
        for (d, s) in p.iter_mut().zip(proposed) {
            *d = *s;
        }
        let z_beta = bundle.z_beta(obs, proposed).ok().map(f32::to_bits);
        let decision = bundle.filter(obs, proposed, mode)?;
        Ok(GoldenRecord {
            obs: o,
            proposed: p,
            mode,
            z_beta,
            decision,
            main: MainOutput::NotRecorded,
        })
    }

    /// [`GoldenRecord::compute`] plus the main policy's action on `obs` (version 2 records).
    ///
    /// # Errors
    /// As [`GoldenRecord::compute`].
    pub fn compute_with_main(
        bundle: &Bundle<'_>,
        obs: &[f32],
        proposed: &[f32],
        mode: Mode,
    ) -> Result<GoldenRecord, FilterError> {
        let mut rec = GoldenRecord::compute(bundle, obs, proposed, mode)?;
        rec.main = main_output(bundle, obs);
        Ok(rec)
    }

    /// Recompute with `bundle` and compare every output bit.
    ///
    /// # Errors
    /// The first [`Mismatch`].
    pub fn replay(&self, bundle: &Bundle<'_>) -> Result<(), Mismatch> {
        let obs_dim = usize::from(bundle.header().obs_dim);
        let act_dim = usize::from(bundle.header().act_dim);
        let obs = self.obs.get(..obs_dim).unwrap_or(&self.obs);
        let proposed = self.proposed.get(..act_dim).unwrap_or(&self.proposed);
        let got =
            GoldenRecord::compute(bundle, obs, proposed, self.mode).map_err(Mismatch::Error)?;
        if got.z_beta != self.z_beta {
            return Err(Mismatch::ZBeta(self.z_beta, got.z_beta));
        }
        let (e, g) = (&self.decision, &got.decision);
        for (i, (a, b)) in e.action.iter().zip(&g.action).enumerate() {
            if a.to_bits() != b.to_bits() {
                return Err(Mismatch::Action(i as u8, a.to_bits(), b.to_bits()));
            }
        }
        if e.k.to_bits() != g.k.to_bits() {
            return Err(Mismatch::K(e.k.to_bits(), g.k.to_bits()));
        }
        if e.z_beta.to_bits() != g.z_beta.to_bits() {
            return Err(Mismatch::DecisionZBeta(
                e.z_beta.to_bits(),
                g.z_beta.to_bits(),
            ));
        }
        if e.intervened != g.intervened || e.candidates != g.candidates || e.act_dim != g.act_dim {
            return Err(Mismatch::Flags);
        }
        match (self.main, main_output(bundle, obs)) {
            (MainOutput::NotRecorded, _) | (MainOutput::Error, MainOutput::Error) => {}
            (MainOutput::Action(want), MainOutput::Action(got)) => {
                for (i, (a, b)) in want.iter().zip(&got).take(act_dim).enumerate() {
                    if a.to_bits() != b.to_bits() {
                        return Err(Mismatch::Main(
                            i as u8,
                            Some(a.to_bits()),
                            Some(b.to_bits()),
                        ));
                    }
                }
            }
            (MainOutput::Action(want), _) => {
                return Err(Mismatch::Main(0, Some(want[0].to_bits()), None));
            }
            (MainOutput::Error, got) => {
                let found = match got {
                    MainOutput::Action(a) => Some(a[0].to_bits()),
                    _ => None,
                };
                return Err(Mismatch::Main(0, None, found));
            }
        }
        Ok(())
    }

    /// Encode as a record of golden file `version` into `out` (at least [`record_len_v`] bytes);
    /// returns the bytes written (0 if `out` is short, the version unknown, or a version-2
    /// record lacks its main output).
    pub fn encode(&self, version: u16, obs_dim: usize, act_dim: usize, out: &mut [u8]) -> usize {
        let v2 = match (version, self.main) {
            (GOLDEN_VERSION, _) => false,
            (GOLDEN_VERSION_MAIN, MainOutput::Error | MainOutput::Action(_)) => true,
            _ => return 0,
        };
        let mut w = Writer { out, pos: 0 };
        for x in self.obs.iter().take(obs_dim) {
            w.put(&x.to_le_bytes());
        }
        for x in self.proposed.iter().take(act_dim) {
            w.put(&x.to_le_bytes());
        }
        let main_error = v2 && self.main == MainOutput::Error;
        w.put(&[
            u8::from(self.mode == Mode::Eval),
            u8::from(self.z_beta.is_none()) | (u8::from(main_error) << 1),
        ]);
        w.put(&self.z_beta.unwrap_or(0).to_le_bytes());
        for x in self.decision.action.iter().take(act_dim) {
            w.put(&x.to_le_bytes());
        }
        w.put(&self.decision.k.to_le_bytes());
        w.put(&self.decision.z_beta.to_le_bytes());
        w.put(&[u8::from(self.decision.intervened), self.decision.candidates]);
        if v2 {
            let main = match self.main {
                MainOutput::Action(a) => a,
                _ => [0.0; MAX_ACT],
            };
            for x in main.iter().take(act_dim) {
                w.put(&x.to_le_bytes());
            }
        }
        if w.pos == record_len_v(version, obs_dim, act_dim) {
            w.pos
        } else {
            0
        }
    }
}

/// `main_action(obs)` as a record holds it.
fn main_output(bundle: &Bundle<'_>, obs: &[f32]) -> MainOutput {
    let mut a = [0.0f32; MAX_ACT];
    let act_dim = usize::from(bundle.header().act_dim);
    match bundle.main_action(obs, a.get_mut(..act_dim).unwrap_or(&mut [])) {
        Ok(()) => MainOutput::Action(a),
        Err(_) => MainOutput::Error,
    }
}

struct Writer<'o> {
    out: &'o mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn put(&mut self, b: &[u8]) {
        if let Some(dst) = self.out.get_mut(self.pos..self.pos + b.len()) {
            dst.copy_from_slice(b);
            self.pos += b.len();
        }
    }
}

struct Reader<'a> {
    b: &'a [u8],
}

impl Reader<'_> {
    fn u8(&mut self) -> u8 {
        let (v, rest) = self
            .b
            .split_first()
            .map(|(v, r)| (*v, r))
            .unwrap_or((0, &[]));
        self.b = rest;
        v
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    fn f32(&mut self) -> f32 {
        f32::from_bits(self.u32())
    }
}

/// Encode the header of a golden file `version` for `count` records into `out` (16 bytes);
/// returns bytes written.
pub fn encode_header(
    version: u16,
    obs_dim: u8,
    act_dim: u8,
    bundle_crc: u32,
    count: u32,
    out: &mut [u8],
) -> usize {
    let mut w = Writer { out, pos: 0 };
    w.put(&GOLDEN_MAGIC);
    w.put(&version.to_le_bytes());
    w.put(&[obs_dim, act_dim]);
    w.put(&bundle_crc.to_le_bytes());
    w.put(&count.to_le_bytes());
    w.pos
}

/// A validated golden file borrowed from bytes.
#[derive(Clone, Copy, Debug)]
pub struct GoldenFile<'a> {
    records: &'a [u8],
    /// File version: 1, or 2 (records carry the main policy's action).
    pub version: u16,
    /// Observation dimension.
    pub obs_dim: u8,
    /// Action dimension.
    pub act_dim: u8,
    /// CRC-32 of the bundle these outputs belong to (compare with [`Bundle::crc`]).
    pub bundle_crc: u32,
    /// Number of records.
    pub count: u32,
}

impl<'a> GoldenFile<'a> {
    /// Parse and check framing and CRC.
    ///
    /// # Errors
    /// A [`GoldenError`].
    pub fn parse(bytes: &'a [u8]) -> Result<GoldenFile<'a>, GoldenError> {
        let body_end = bytes.len().checked_sub(4).ok_or(GoldenError::Size)?;
        let (content, crc) = bytes.split_at_checked(body_end).ok_or(GoldenError::Size)?;
        let mut r = Reader { b: content };
        let magic = [r.u8(), r.u8(), r.u8(), r.u8()];
        if content.len() < GOLDEN_HEADER_LEN {
            return Err(GoldenError::Size);
        }
        if magic != GOLDEN_MAGIC {
            return Err(GoldenError::BadMagic);
        }
        let version = u16::from_le_bytes([r.u8(), r.u8()]);
        if version != GOLDEN_VERSION && version != GOLDEN_VERSION_MAIN {
            return Err(GoldenError::UnsupportedVersion);
        }
        let (obs_dim, act_dim) = (r.u8(), r.u8());
        if obs_dim == 0
            || usize::from(obs_dim) > MAX_OBS
            || act_dim == 0
            || usize::from(act_dim) > MAX_ACT
        {
            return Err(GoldenError::Dims);
        }
        let bundle_crc = r.u32();
        let count = r.u32();
        let rl = record_len_v(version, usize::from(obs_dim), usize::from(act_dim));
        let records = content.get(GOLDEN_HEADER_LEN..).ok_or(GoldenError::Size)?;
        if (records.len() as u64) != u64::from(count) * rl as u64 {
            return Err(GoldenError::Size);
        }
        if (Reader { b: crc }).u32() != crc32(content) {
            return Err(GoldenError::CrcMismatch);
        }
        Ok(GoldenFile {
            records,
            version,
            obs_dim,
            act_dim,
            bundle_crc,
            count,
        })
    }

    /// Record `i` (`None` past the end).
    pub fn record(&self, i: usize) -> Option<GoldenRecord> {
        let (od, ad) = (usize::from(self.obs_dim), usize::from(self.act_dim));
        let rl = record_len_v(self.version, od, ad);
        let mut r = Reader {
            b: self
                .records
                .get(i.checked_mul(rl)?..i.checked_add(1)?.checked_mul(rl)?)?,
        };
        let mut obs = [0.0f32; MAX_OBS];
        for o in obs.iter_mut().take(od) {
            *o = r.f32();
        }
        let mut proposed = [0.0f32; MAX_ACT];
        for p in proposed.iter_mut().take(ad) {
            *p = r.f32();
        }
        let mode = if r.u8() == 1 { Mode::Eval } else { Mode::Train };
        let flags = r.u8();
        let zb = r.u32();
        let mut action = [0.0f32; MAX_ACT];
        for a in action.iter_mut().take(ad) {
            *a = r.f32();
        }
        let k = r.f32();
        let z_beta = r.f32();
        let intervened = r.u8() != 0;
        let candidates = r.u8();
        let main = if self.version == GOLDEN_VERSION_MAIN {
            let mut m = [0.0f32; MAX_ACT];
            for x in m.iter_mut().take(ad) {
                *x = r.f32();
            }
            if flags & 2 == 0 {
                MainOutput::Action(m)
            } else {
                MainOutput::Error
            }
        } else {
            MainOutput::NotRecorded
        };
        Some(GoldenRecord {
            obs,
            proposed,
            mode,
            z_beta: if flags & 1 == 0 { Some(zb) } else { None },
            decision: Decision {
                action,
                act_dim: self.act_dim,
                k,
                z_beta,
                intervened,
                candidates,
            },
            main,
        })
    }

    /// All records in order.
    pub fn records(&self) -> impl Iterator<Item = GoldenRecord> + '_ {
        (0..self.count as usize).map_while(|i| self.record(i))
    }

    /// Replay every record against `bundle`; returns the index and kind of the first mismatch.
    ///
    /// # Errors
    /// `(index, mismatch)`; index `u32::MAX` with [`Mismatch::Flags`] if the bundle CRC or the
    /// dimensions differ from the file's.
    pub fn replay_all(&self, bundle: &Bundle<'_>) -> Result<u32, (u32, Mismatch)> {
        let h = bundle.header();
        if bundle.crc() != self.bundle_crc || h.obs_dim != self.obs_dim || h.act_dim != self.act_dim
        {
            return Err((u32::MAX, Mismatch::Flags));
        }
        for (i, rec) in self.records().enumerate() {
            rec.replay(bundle).map_err(|m| (i as u32, m))?;
        }
        Ok(self.count)
    }
}
