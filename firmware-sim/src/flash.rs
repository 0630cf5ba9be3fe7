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

/// What [`flash_bundle`] wrote; its `Display` is the summary line `flash` prints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Written {
    /// The slot written.
    pub slot: Slot,
    /// Its sequence number.
    pub sequence: u32,
    /// The bundle's CRC.
    pub crc: u32,
    /// Bytes written (the bundle's length).
    pub len: usize,
    /// The other slot's status line, after the write.
    pub other: String,
}

impl fmt::Display for Written {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "wrote {} bytes (bundle CRC {:#010x}) to slot {}, sequence {}; verified; {}",
            self.len, self.crc, self.slot, self.sequence, self.other
        )
    }
}

/// Flash `bundle` bytes into `flash`: into the planned slot ([`plan_update`]) unless one is
/// forced, then boot it back and check that the written slot is the one that boots.
///
/// # Errors
/// A bundle that does not parse (`refusing to flash: …`), a flash failure, or a written slot
/// that does not boot.
pub fn flash_bundle(
    flash: &mut Flash,
    bundle: &[u8],
    forced: Option<Slot>,
) -> anyhow::Result<Written> {
    let parsed = shield_core::Bundle::parse(bundle)
        .map_err(|e| anyhow::anyhow!("refusing to flash: {e}"))?;
    let crc = parsed.crc();
    let (report, _) = crate::sil::boot_flash(flash);
    let (slot, sequence) = plan_update(&report, forced);
    flash.write_image(slot, bundle, PayloadKind::Bundle, sequence)?;
    let (after, _) = crate::sil::boot_flash(flash);
    if after.chosen != Some(slot) {
        anyhow::bail!(
            "slot {slot} does not boot after writing it: {}",
            crate::report::slot_line(&after, slot)
        );
    }
    Ok(Written {
        slot,
        sequence,
        crc,
        len: bundle.len(),
        other: crate::report::slot_line(&after, slot.other()),
    })
}

/// A fresh flash of [`DEFAULT_SLOT_LEN`] slots holding `bundle` (in slot a, sequence 1), as a
/// deployment from the factory would be.
///
/// # Errors
/// As [`flash_bundle`].
pub fn with_bundle(bundle: &[u8]) -> anyhow::Result<Flash> {
    let mut flash = Flash::erased(DEFAULT_SLOT_LEN)?;
    flash_bundle(&mut flash, bundle, None)?;
    Ok(flash)
}

/// Flash `bundle` into the image file `image` (created erased, with slots of `slot_size` bytes, if
/// it does not exist) and save it; what `firmware-sim flash` does.
///
/// # Errors
/// A `slot_size` that is not a positive multiple of [`SECTOR_LEN`] for a new image, an image
/// that cannot be read or saved, and the errors of [`flash_bundle`] (named with the image).
pub fn flash_file(
    image: &Path,
    bundle: &[u8],
    forced: Option<Slot>,
    slot_size: usize,
) -> anyhow::Result<Written> {
    let mut flash = if image.exists() {
        Flash::load(image)?
    } else {
        if slot_size == 0 || !slot_size.is_multiple_of(SECTOR_LEN) {
            anyhow::bail!("--slot-size {slot_size} is not a positive multiple of {SECTOR_LEN}");
        }
        Flash::erased(slot_size)?
    };
    let written = flash_bundle(&mut flash, bundle, forced)
        .map_err(|e| e.context(format!("{}", image.display())))?;
    flash.save(image)?;
    Ok(written)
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

    fn synthetic(task: tasks::TaskId) -> Vec<u8> {
        crate::synthetic::bundle(&crate::synthetic::Synthetic::new(task))
    }

    #[test]
    fn flashing_a_bundle_alternates_slots_and_boots_what_it_wrote() {
        let cartpole = synthetic(tasks::TaskId::CartpoleMove);
        let quad = synthetic(tasks::TaskId::Quadrotor);
        let crc = |b: &[u8]| shield_core::Bundle::parse(b).unwrap().crc();
        let mut f = Flash::erased(DEFAULT_SLOT_LEN).unwrap();
        assert_eq!(crate::sil::booted_task(&f), None);
        assert_eq!(crate::sil::booted_bytes(&f), None);
        let w = flash_bundle(&mut f, &cartpole, None).unwrap();
        assert_eq!((w.slot, w.sequence, w.len), (Slot::A, 1, cartpole.len()));
        assert_eq!(w.crc, crc(&cartpole));
        assert_eq!(
            w.to_string(),
            format!(
                "wrote {} bytes (bundle CRC {:#010x}) to slot a, sequence 1; verified; {}",
                cartpole.len(),
                w.crc,
                w.other
            )
        );
        assert_eq!(
            crate::sil::booted_task(&f),
            Some(tasks::TaskId::CartpoleMove)
        );
        assert_eq!(crate::sil::booted_bytes(&f), Some(&cartpole[..]));
        let w = flash_bundle(&mut f, &quad, None).unwrap();
        assert_eq!((w.slot, w.sequence), (Slot::B, 2));
        assert_eq!(crate::sil::booted_task(&f), Some(tasks::TaskId::Quadrotor));
        assert_eq!(crate::sil::booted_bytes(&f), Some(&quad[..]));
        // A forced slot, and a refused bundle that leaves the flash as it was.
        let w = flash_bundle(&mut f, &cartpole, Some(Slot::B)).unwrap();
        assert_eq!((w.slot, w.sequence), (Slot::B, 3));
        let before = f.clone();
        let e = flash_bundle(&mut f, b"not a bundle", None).unwrap_err();
        assert!(format!("{e:#}").starts_with("refusing to flash: "), "{e:#}");
        assert_eq!(f, before);
        assert_eq!(with_bundle(&quad).unwrap().slot_len(), DEFAULT_SLOT_LEN);
        assert_eq!(
            crate::sil::booted_task(&with_bundle(&quad).unwrap()),
            Some(tasks::TaskId::Quadrotor)
        );
    }

    #[test]
    fn flashing_a_file_creates_it_checks_the_slot_size_and_names_the_image() {
        let dir = std::env::temp_dir().join(format!("fw-flash-file-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("flash.img");
        let bundle = synthetic(tasks::TaskId::PointGoal);
        let e = flash_file(&path, &bundle, None, 1000).unwrap_err();
        assert_eq!(
            format!("{e:#}"),
            "--slot-size 1000 is not a positive multiple of 4096"
        );
        assert!(!path.exists());
        let w = flash_file(&path, &bundle, None, 64 * SECTOR_LEN).unwrap();
        assert_eq!((w.slot, w.sequence), (Slot::A, 1));
        let w = flash_file(&path, &bundle, None, 1000).unwrap();
        assert_eq!(
            (w.slot, w.sequence),
            (Slot::B, 2),
            "an existing image keeps its size"
        );
        let f = Flash::load(&path).unwrap();
        assert_eq!(f.slot_len(), 64 * SECTOR_LEN);
        assert_eq!(crate::sil::booted_task(&f), Some(tasks::TaskId::PointGoal));
        let e = flash_file(&path, b"junk", None, 0).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.starts_with(&format!("{}: refusing to flash: ", path.display())),
            "{msg}"
        );
        fs::remove_dir_all(&dir).unwrap();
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
