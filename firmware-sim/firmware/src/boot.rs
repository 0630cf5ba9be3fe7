//! Boot: pick the newest valid slot, refuse a bad one with its reason, safe-stop when none is valid.
//!
//! A slot is valid when its image verifies (`crate::image::verify`), carries the expected payload
//! kind and the payload passes the caller's check (for bundles: `shield_core::Bundle::parse`, which
//! checks the bundle's own CRC, version and shapes). Of two valid slots the higher `sequence` boots
//! (ties go to A). An invalid slot never boots, whatever its sequence claims.

use core::fmt;

use crate::image::{self, ImageError, PayloadKind};

/// One of the two flash slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    /// The first slot (lower address).
    A,
    /// The second slot.
    B,
}

impl Slot {
    /// The other slot.
    pub const fn other(self) -> Slot {
        match self {
            Slot::A => Slot::B,
            Slot::B => Slot::A,
        }
    }
}

impl fmt::Display for Slot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Slot::A => "a",
            Slot::B => "b",
        })
    }
}

/// Why a slot was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlotError<E> {
    /// The image header or payload CRC failed.
    Image(ImageError),
    /// The image is valid but holds something else than expected.
    WrongKind {
        /// The kind found.
        found: PayloadKind,
    },
    /// The payload failed the caller's check (e.g. a `BundleError`).
    Payload(E),
}

impl<E: fmt::Display> fmt::Display for SlotError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SlotError::Image(e) => write!(f, "{e}"),
            SlotError::WrongKind { found } => write!(f, "holds {found}, not a bundle"),
            SlotError::Payload(e) => write!(f, "payload rejected: {e}"),
        }
    }
}

/// What boot found in one slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlotStatus<E> {
    /// A valid image with this update counter.
    Valid {
        /// The image's update counter.
        sequence: u32,
    },
    /// Refused, with the reason.
    Invalid(SlotError<E>),
}

/// The outcome of boot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BootReport<E> {
    /// Status of slot A.
    pub a: SlotStatus<E>,
    /// Status of slot B.
    pub b: SlotStatus<E>,
    /// The slot that boots; `None` means safe-stop (no valid slot).
    pub chosen: Option<Slot>,
}

impl<E> BootReport<E> {
    /// Status of `slot`.
    pub fn status(&self, slot: Slot) -> &SlotStatus<E> {
        match slot {
            Slot::A => &self.a,
            Slot::B => &self.b,
        }
    }
}

/// Check one slot: image, kind, then the payload with `check`.
///
/// # Errors
/// The first failing check, as a [`SlotError`].
pub fn check_slot<'a, T, E>(
    slot: &'a [u8],
    kind: PayloadKind,
    check: &impl Fn(&'a [u8]) -> Result<T, E>,
) -> Result<(u32, T), SlotError<E>> {
    let (sequence, payload) = image_payload(slot, kind)?;
    let value = check(payload).map_err(SlotError::Payload)?;
    Ok((sequence, value))
}

/// The image checks of [`check_slot`]: the update counter and the payload of a valid image of
/// the expected kind.
fn image_payload<E>(slot: &[u8], kind: PayloadKind) -> Result<(u32, &[u8]), SlotError<E>> {
    let (header, payload) = image::verify(slot).map_err(SlotError::Image)?;
    if header.kind != kind {
        return Err(SlotError::WrongKind { found: header.kind });
    }
    Ok((header.sequence, payload))
}

/// Boot from two slots: returns the report and the checked payload of the chosen slot.
///
/// Each slot is checked and its payload dropped at once; the chosen slot is then checked again
/// to produce the payload. The second check costs one more verification at boot, but only one
/// checked payload (a `Bundle`, ~1.8 kB on the Cortex-M4) is ever on the stack, not three. The
/// check is deterministic on the same bytes; should the chosen slot fail it anyway (flash
/// changed underneath), boot stays in safe-stop rather than run something unchecked.
/// Never inlined, so that stack is released before the caller runs the control loop.
#[inline(never)]
pub fn boot<'a, T, E: Copy>(
    slot_a: &'a [u8],
    slot_b: &'a [u8],
    kind: PayloadKind,
    check: impl Fn(&'a [u8]) -> Result<T, E>,
) -> (BootReport<E>, Option<T>) {
    let a = slot_status(slot_a, kind, &check);
    let b = slot_status(slot_b, kind, &check);
    let chosen = match (a, b) {
        (SlotStatus::Valid { sequence: sa }, SlotStatus::Valid { sequence: sb }) => {
            Some(if sb > sa { Slot::B } else { Slot::A })
        }
        (SlotStatus::Valid { .. }, SlotStatus::Invalid(_)) => Some(Slot::A),
        (SlotStatus::Invalid(_), SlotStatus::Valid { .. }) => Some(Slot::B),
        (SlotStatus::Invalid(_), SlotStatus::Invalid(_)) => None,
    };
    let value = match chosen {
        Some(Slot::A) => checked_payload(slot_a, kind, &check),
        Some(Slot::B) => checked_payload(slot_b, kind, &check),
        None => None,
    };
    let chosen = chosen.filter(|_| value.is_some());
    (BootReport { a, b, chosen }, value)
}

/// Check one slot and keep only its status: the checked payload is dropped here, so it never
/// shares the stack with the one [`boot`] returns (nor is it copied into a `Result<(u32, T), _>`
/// on top of the check's own result).
#[inline(never)]
fn slot_status<'a, T, E: Copy>(
    slot: &'a [u8],
    kind: PayloadKind,
    check: &impl Fn(&'a [u8]) -> Result<T, E>,
) -> SlotStatus<E> {
    let checked = image_payload(slot, kind).and_then(|(sequence, payload)| {
        check(payload).map(|_| sequence).map_err(SlotError::Payload)
    });
    match checked {
        Ok(sequence) => SlotStatus::Valid { sequence },
        Err(e) => SlotStatus::Invalid(e),
    }
}

/// The checked payload of the chosen slot (`None` if it fails after all).
#[inline(never)]
fn checked_payload<'a, T, E>(
    slot: &'a [u8],
    kind: PayloadKind,
    check: &impl Fn(&'a [u8]) -> Result<T, E>,
) -> Option<T> {
    check_slot(slot, kind, check).ok().map(|(_, v)| v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::{ImageHeader, HEADER_LEN};

    fn slot(payload: &[u8], seq: u32) -> [u8; 64] {
        let mut s = [0xFFu8; 64];
        s[..HEADER_LEN]
            .copy_from_slice(&ImageHeader::for_payload(payload, PayloadKind::Bundle, seq).encode());
        s[HEADER_LEN..HEADER_LEN + payload.len()].copy_from_slice(payload);
        s
    }

    fn accept(p: &[u8]) -> Result<usize, &'static str> {
        if p.first() == Some(&b'!') {
            Err("starts with !")
        } else {
            Ok(p.len())
        }
    }

    #[test]
    fn newest_valid_slot_boots() {
        let (r, v) = boot(
            &slot(b"old", 1),
            &slot(b"newer", 2),
            PayloadKind::Bundle,
            accept,
        );
        assert_eq!(r.chosen, Some(Slot::B));
        assert_eq!(v, Some(5));
        let (r, _) = boot(
            &slot(b"new", 9),
            &slot(b"old", 2),
            PayloadKind::Bundle,
            accept,
        );
        assert_eq!(r.chosen, Some(Slot::A));
    }

    #[test]
    fn bad_newer_slot_is_refused_and_the_other_boots() {
        let mut b = slot(b"newer", 2);
        b[HEADER_LEN + 1] ^= 4;
        let (r, v) = boot(&slot(b"old", 1), &b, PayloadKind::Bundle, accept);
        assert_eq!(r.chosen, Some(Slot::A));
        assert_eq!(v, Some(3));
        assert!(matches!(
            r.b,
            SlotStatus::Invalid(SlotError::Image(ImageError::PayloadCrc { .. }))
        ));
        let (r, _) = boot(
            &slot(b"ok", 1),
            &slot(b"!bad", 5),
            PayloadKind::Bundle,
            accept,
        );
        assert_eq!(r.chosen, Some(Slot::A));
        assert_eq!(
            r.b,
            SlotStatus::Invalid(SlotError::Payload("starts with !"))
        );
    }

    #[test]
    fn no_valid_slot_is_safe_stop() {
        let (r, v) = boot(&[0xFF; 64], &slot(b"!x", 1), PayloadKind::Bundle, accept);
        assert_eq!(r.chosen, None);
        assert_eq!(v, None);
        assert_eq!(
            r.a,
            SlotStatus::Invalid(SlotError::Image(ImageError::Empty))
        );
        let (r, _) = boot(&slot(b"x", 1), &slot(b"y", 2), PayloadKind::Golden, accept);
        assert_eq!(r.chosen, None);
        assert_eq!(
            r.a,
            SlotStatus::Invalid(SlotError::WrongKind {
                found: PayloadKind::Bundle
            })
        );
    }
}
