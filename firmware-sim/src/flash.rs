//! Simulated NOR flash: a file erased to 0xFF, programming that can only clear bits, sector erase,
//! write-then-verify, and two image slots so a bad update never replaces the last good one.
//!
//! Layout of an image file of `2 * slot_len` bytes (`slot_len` a multiple of [`SECTOR_LEN`]):
//!
//! ```text
//! 0            slot_len          2*slot_len
//! | slot a      | slot b          |
//! | header(32) payload ... 0xFF   | header(32) payload ... 0xFF |
//! ```
//!
//! An update goes to the slot that does not hold the newest valid image (unless a slot is forced),
//! erases only that slot, programs the payload first and the header last, and reads both back. A
//! crash or a failed verify therefore leaves the other slot, the last good image, untouched.

use std::fmt;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use shield_firmware::boot::{self, BootReport, Slot, SlotStatus};
use shield_firmware::image::{ImageHeader, PayloadKind, HEADER_LEN};

/// Erase granularity in bytes (a typical 4 KiB NOR sector).
pub const SECTOR_LEN: usize = 4096;
/// Default slot size: 2 MiB, enough for an f32 bundle at the paper's network size.
pub const DEFAULT_SLOT_LEN: usize = 2 << 20;

/// A flash operation that failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FlashError {
    /// Programming would set a bit that is 0 (only an erase sets bits).
    WouldSetBits {
        /// First offending byte address.
        addr: usize,
        /// The byte in flash.
        have: u8,
        /// The byte asked for.
        want: u8,
    },
    /// The range runs past the end of the flash.
    OutOfRange {
        /// Start address.
        addr: usize,
        /// Length.
        len: usize,
        /// Flash size.
        size: usize,
    },
    /// Read-back after programming differs.
    VerifyFailed {
        /// First differing address.
        addr: usize,
    },
    /// The payload does not fit in a slot.
    PayloadTooLarge {
        /// Payload length.
        len: usize,
        /// Room in a slot after the header.
        capacity: usize,
    },
    /// The flash size is not two whole slots of whole sectors.
    BadGeometry {
        /// Flash size found.
        size: usize,
    },
}

impl fmt::Display for FlashError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FlashError::WouldSetBits { addr, have, want } => write!(
                f,
                "programming {want:#04x} over {have:#04x} at {addr:#x} would set bits: erase the sector first"
            ),
            FlashError::OutOfRange { addr, len, size } => write!(
                f,
                "range {addr:#x}..{:#x} is outside the {size}-byte flash",
                addr + len
            ),
            FlashError::VerifyFailed { addr } => write!(f, "verify after write failed at {addr:#x}"),
            FlashError::PayloadTooLarge { len, capacity } => write!(
                f,
                "payload of {len} bytes does not fit a slot ({capacity} bytes after the header); use a larger image"
            ),
            FlashError::BadGeometry { size } => write!(
                f,
                "flash of {size} bytes is not two slots of whole {SECTOR_LEN}-byte sectors"
            ),
        }
    }
}

impl std::error::Error for FlashError {}

/// The simulated flash device: bytes in memory, saved to and loaded from an image file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Flash {
    bytes: Vec<u8>,
}

impl Flash {
    /// A fully erased flash of two slots of `slot_len` bytes each.
    ///
    /// # Errors
    /// `BadGeometry` if `slot_len` is zero or not a multiple of [`SECTOR_LEN`].
    pub fn erased(slot_len: usize) -> Result<Flash, FlashError> {
        Flash::from_bytes(vec![0xFF; slot_len.saturating_mul(2)])
    }

    /// Wrap raw image bytes (e.g. read from a file).
    ///
    /// # Errors
    /// `BadGeometry` unless the length is two slots of whole sectors.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Flash, FlashError> {
        let size = bytes.len();
        if size == 0 || !size.is_multiple_of(2 * SECTOR_LEN) {
            return Err(FlashError::BadGeometry { size });
        }
        Ok(Flash { bytes })
    }

    /// Load an image file.
    ///
    /// # Errors
    /// I/O errors, or a file whose size is not a valid geometry.
    pub fn load(path: &Path) -> anyhow::Result<Flash> {
        let bytes = fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Flash::from_bytes(bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// Save to `path` atomically (write a sibling temporary file, then rename), so a crash
    /// mid-save never leaves a half-written image.
    ///
    /// # Errors
    /// I/O errors, naming the path.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let tmp = tmp_sibling(path);
        let write = || -> std::io::Result<()> {
            let mut f = fs::File::create(&tmp)?;
            f.write_all(&self.bytes)?;
            f.sync_all()?;
            fs::rename(&tmp, path)
        };
        write().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// All bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Mutable bytes, for fault injection (bit flips) only: real flash cannot do this.
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.bytes
    }

    /// Size of one slot.
    pub fn slot_len(&self) -> usize {
        self.bytes.len() / 2
    }

    /// Byte range of `slot`.
    pub fn slot_range(&self, slot: Slot) -> std::ops::Range<usize> {
        let n = self.slot_len();
        match slot {
            Slot::A => 0..n,
            Slot::B => n..2 * n,
        }
    }

    /// The bytes of `slot`.
    pub fn slot(&self, slot: Slot) -> &[u8] {
        &self.bytes[self.slot_range(slot)]
    }

    fn check_range(&self, addr: usize, len: usize) -> Result<(), FlashError> {
        match addr.checked_add(len) {
            Some(end) if end <= self.bytes.len() => Ok(()),
            _ => Err(FlashError::OutOfRange {
                addr,
                len,
                size: self.bytes.len(),
            }),
        }
    }

    /// Erase the sector holding `addr` to 0xFF.
    ///
    /// # Errors
    /// `OutOfRange` past the end.
    pub fn erase_sector(&mut self, addr: usize) -> Result<(), FlashError> {
        self.check_range(addr, 1)?;
        let start = addr / SECTOR_LEN * SECTOR_LEN;
        self.bytes[start..start + SECTOR_LEN].fill(0xFF);
        Ok(())
    }

    /// Program `data` at `addr`. Like NOR flash, programming can only clear bits: a byte that
    /// would need a 0 → 1 transition is refused before anything is written.
    ///
    /// # Errors
    /// `OutOfRange`, or `WouldSetBits` naming the first offending byte.
    pub fn program(&mut self, addr: usize, data: &[u8]) -> Result<(), FlashError> {
        self.check_range(addr, data.len())?;
        let target = &mut self.bytes[addr..addr + data.len()];
        if let Some(i) = target.iter().zip(data).position(|(&h, &w)| w & !h != 0) {
            return Err(FlashError::WouldSetBits {
                addr: addr + i,
                have: target[i],
                want: data[i],
            });
        }
        for (h, &w) in target.iter_mut().zip(data) {
            *h &= w;
        }
        Ok(())
    }

    /// Program, then read back and compare.
    ///
    /// # Errors
    /// As [`Flash::program`], or `VerifyFailed`.
    pub fn program_verified(&mut self, addr: usize, data: &[u8]) -> Result<(), FlashError> {
        self.program(addr, data)?;
        match self.bytes[addr..addr + data.len()]
            .iter()
            .zip(data)
            .position(|(h, w)| h != w)
        {
            Some(i) => Err(FlashError::VerifyFailed { addr: addr + i }),
            None => Ok(()),
        }
    }

    /// Write `payload` as an image into `slot`: erase the sectors it needs, program the payload,
    /// then the header last (an interrupted write leaves no valid header), verifying each.
    ///
    /// # Errors
    /// `PayloadTooLarge`, or any program / verify failure.
    pub fn write_image(
        &mut self,
        slot: Slot,
        payload: &[u8],
        kind: PayloadKind,
        sequence: u32,
    ) -> Result<(), FlashError> {
        let range = self.slot_range(slot);
        let capacity = range.len() - HEADER_LEN;
        if payload.len() > capacity {
            return Err(FlashError::PayloadTooLarge {
                len: payload.len(),
                capacity,
            });
        }
        let used = HEADER_LEN + payload.len();
        for sector in (range.start..range.start + used).step_by(SECTOR_LEN) {
            self.erase_sector(sector)?;
        }
        self.program_verified(range.start + HEADER_LEN, payload)?;
        let header = ImageHeader::for_payload(payload, kind, sequence).encode();
        self.program_verified(range.start, &header)
    }

    /// Boot as the firmware would, with `check` validating the payload.
    pub fn boot<'a, T, E: Copy>(
        &'a self,
        kind: PayloadKind,
        check: impl Fn(&'a [u8]) -> Result<T, E>,
    ) -> (BootReport<E>, Option<T>) {
        boot::boot(self.slot(Slot::A), self.slot(Slot::B), kind, check)
    }
}

/// Where an update goes and with which sequence number: by default the slot that does not
/// hold the newest valid image, so the last good image survives a bad update.
pub fn plan_update<E>(report: &BootReport<E>, forced: Option<Slot>) -> (Slot, u32) {
    let seq = |s: &SlotStatus<E>| match s {
        SlotStatus::Valid { sequence } => Some(*sequence),
        SlotStatus::Invalid(_) => None,
    };
    let newest = seq(&report.a).into_iter().chain(seq(&report.b)).max();
    let target = forced.unwrap_or(match report.chosen {
        Some(current) => current.other(),
        None => Slot::A,
    });
    (target, newest.map_or(1, |n| n.wrapping_add(1)))
}

fn tmp_sibling(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(p: &[u8]) -> Result<usize, ()> {
        Ok(p.len())
    }

    #[test]
    fn erased_is_ff_and_program_only_clears_bits() {
        let mut f = Flash::erased(SECTOR_LEN).unwrap();
        assert!(f.bytes().iter().all(|&b| b == 0xFF));
        f.program(10, &[0xF0]).unwrap();
        f.program(10, &[0x30]).unwrap();
        assert_eq!(f.bytes()[10], 0x30);
        assert_eq!(
            f.program(10, &[0x31]),
            Err(FlashError::WouldSetBits {
                addr: 10,
                have: 0x30,
                want: 0x31
            })
        );
        f.erase_sector(100).unwrap();
        assert_eq!(f.bytes()[10], 0xFF);
        assert!(matches!(
            f.program(2 * SECTOR_LEN - 1, &[0, 0]),
            Err(FlashError::OutOfRange { .. })
        ));
        assert_eq!(
            Flash::from_bytes(vec![0xFF; 100]),
            Err(FlashError::BadGeometry { size: 100 })
        );
    }

    #[test]
    fn updates_alternate_slots_and_keep_the_last_good() {
        let mut f = Flash::erased(SECTOR_LEN).unwrap();
        for (i, payload) in [&b"one"[..], b"two", b"three"].iter().enumerate() {
            let (report, _) = f.boot(PayloadKind::Bundle, ok);
            let (slot, seq) = plan_update(&report, None);
            assert_eq!(seq, i as u32 + 1);
            f.write_image(slot, payload, PayloadKind::Bundle, seq)
                .unwrap();
            let (report, len) = f.boot(PayloadKind::Bundle, ok);
            assert_eq!(report.chosen, Some(slot));
            assert_eq!(len, Some(payload.len()));
        }
        // "three" went to slot a; "two" is still in b.
        let (report, _) = f.boot(PayloadKind::Bundle, ok);
        assert_eq!(report.chosen, Some(Slot::A));
        assert_eq!(report.b, SlotStatus::Valid { sequence: 2 });
        assert!(matches!(
            f.write_image(Slot::A, &vec![0; SECTOR_LEN], PayloadKind::Bundle, 9),
            Err(FlashError::PayloadTooLarge { .. })
        ));
    }

    /// Issue 5, test 6: every single-bit flip of the newest image's header and payload is
    /// detected, and the older slot boots instead.
    #[test]
    fn every_single_bit_flip_is_detected_and_the_other_slot_boots() {
        let mut f = Flash::erased(SECTOR_LEN).unwrap();
        f.write_image(Slot::A, b"last good", PayloadKind::Bundle, 1)
            .unwrap();
        let payload: Vec<u8> = (0u8..40).collect();
        f.write_image(Slot::B, &payload, PayloadKind::Bundle, 2)
            .unwrap();
        assert_eq!(f.boot(PayloadKind::Bundle, ok).0.chosen, Some(Slot::B));
        let start = f.slot_range(Slot::B).start;
        let mut flips = 0;
        for byte in start..start + HEADER_LEN + payload.len() {
            for bit in 0..8 {
                let mut bad = f.clone();
                bad.bytes_mut()[byte] ^= 1 << bit;
                let (report, len) = bad.boot(PayloadKind::Bundle, ok);
                assert_eq!(report.chosen, Some(Slot::A), "flip at {byte:#x} bit {bit}");
                assert_eq!(len, Some(9));
                assert!(matches!(report.b, SlotStatus::Invalid(_)));
                flips += 1;
            }
        }
        assert_eq!(flips, (HEADER_LEN + 40) * 8);
    }

    #[test]
    fn save_and_load_round_trip() {
        let dir = std::env::temp_dir().join(format!("fw-flash-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("flash.img");
        let mut f = Flash::erased(SECTOR_LEN).unwrap();
        f.write_image(Slot::B, b"payload", PayloadKind::Bundle, 3)
            .unwrap();
        f.save(&path).unwrap();
        assert_eq!(Flash::load(&path).unwrap(), f);
        fs::remove_dir_all(&dir).unwrap();
    }
}
