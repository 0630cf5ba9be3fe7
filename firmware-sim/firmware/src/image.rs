//! Flash image header: the 32-byte record in front of every payload in a slot.
//!
//! ```text
//! offset size field
//!   0     4  magic        b"DRIM"
//!   4     2  version      1 (anything else is refused)
//!   6     2  header_len   32
//!   8     4  sequence     update counter; the valid slot with the highest one boots
//!  12     4  payload_len  bytes of payload after the header
//!  16     4  payload_crc  CRC-32 (ISO-HDLC, as zlib) of the payload
//!  20     2  kind         what the payload is (`PayloadKind`)
//!  22     6  reserved     zero
//!  28     4  header_crc   CRC-32 of bytes 0..28
//! ```
//! All integers little-endian. An erased header (all 0xFF) is an empty slot. CRC-32 detects every
//! single-bit and every double-bit error at these lengths, so one flipped bit anywhere in the header
//! or payload always makes the slot invalid (tested bit by bit in the simulator crate).

use core::fmt;

/// Size of the image header in bytes.
pub const HEADER_LEN: usize = 32;
/// The four magic bytes that open a header.
pub const MAGIC: [u8; 4] = *b"DRIM";
/// The only header version this firmware accepts.
pub const VERSION: u16 = 1;

/// CRC-32 (ISO-HDLC, the zlib / PNG polynomial) of `bytes`: shield-core's, the same the bundle ends with.
pub use shield_core::crc32;

/// What an image carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PayloadKind {
    /// A shield-core bundle (the normal case).
    Bundle,
    /// Golden vectors (`weights/*.golden`) for the Cortex-M4 replay.
    Golden,
    /// A benchmark job for the Cortex-M4 build (`crate::bench::Job`).
    BenchJob,
    /// A layer-kernel benchmark job for the Cortex-M4 build (`crate::layer_bench`).
    LayerBench,
}

impl PayloadKind {
    /// The on-flash code of this kind.
    pub const fn code(self) -> u16 {
        match self {
            PayloadKind::Bundle => 1,
            PayloadKind::Golden => 2,
            PayloadKind::BenchJob => 3,
            PayloadKind::LayerBench => 4,
        }
    }

    /// The kind with on-flash code `code`, if any.
    pub const fn from_code(code: u16) -> Option<PayloadKind> {
        match code {
            1 => Some(PayloadKind::Bundle),
            2 => Some(PayloadKind::Golden),
            3 => Some(PayloadKind::BenchJob),
            4 => Some(PayloadKind::LayerBench),
            _ => None,
        }
    }
}

impl fmt::Display for PayloadKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PayloadKind::Bundle => "bundle",
            PayloadKind::Golden => "golden vectors",
            PayloadKind::BenchJob => "bench job",
            PayloadKind::LayerBench => "layer bench job",
        })
    }
}

/// A decoded image header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageHeader {
    /// Update counter: of two valid slots, the higher one is newer.
    pub sequence: u32,
    /// Payload length in bytes.
    pub payload_len: u32,
    /// CRC-32 of the payload.
    pub payload_crc: u32,
    /// What the payload is.
    pub kind: PayloadKind,
}

/// Why a slot does not hold a valid image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageError {
    /// The slot is shorter than a header.
    SlotTooSmall {
        /// Slot length in bytes.
        len: usize,
    },
    /// The header is erased flash (all 0xFF): nothing was ever written here.
    Empty,
    /// The first four bytes are not `DRIM`.
    BadMagic,
    /// A header version this firmware does not know.
    UnsupportedVersion {
        /// The version found.
        found: u16,
    },
    /// The header length field is not 32.
    BadHeaderLen {
        /// The length found.
        found: u16,
    },
    /// The header CRC does not match its bytes.
    HeaderCrc {
        /// CRC stored in the header.
        stored: u32,
        /// CRC computed over the header bytes.
        computed: u32,
    },
    /// Unknown payload kind code.
    UnknownKind {
        /// The code found.
        found: u16,
    },
    /// The payload length runs past the end of the slot.
    PayloadTooLong {
        /// Payload length from the header.
        len: u32,
        /// Bytes available after the header.
        capacity: usize,
    },
    /// The payload CRC does not match the payload bytes.
    PayloadCrc {
        /// CRC stored in the header.
        stored: u32,
        /// CRC computed over the payload.
        computed: u32,
    },
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ImageError::SlotTooSmall { len } => {
                write!(
                    f,
                    "slot of {len} bytes cannot hold a {HEADER_LEN}-byte header"
                )
            }
            ImageError::Empty => f.write_str("empty (erased) slot"),
            ImageError::BadMagic => f.write_str("bad image magic (expected DRIM)"),
            ImageError::UnsupportedVersion { found } => {
                write!(
                    f,
                    "unsupported image header version {found} (expected {VERSION})"
                )
            }
            ImageError::BadHeaderLen { found } => {
                write!(f, "bad image header length {found} (expected {HEADER_LEN})")
            }
            ImageError::HeaderCrc { stored, computed } => write!(
                f,
                "image header CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            ),
            ImageError::UnknownKind { found } => write!(f, "unknown payload kind {found}"),
            ImageError::PayloadTooLong { len, capacity } => write!(
                f,
                "payload length {len} exceeds the {capacity} bytes left in the slot"
            ),
            ImageError::PayloadCrc { stored, computed } => write!(
                f,
                "payload CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            ),
        }
    }
}

impl ImageHeader {
    /// A header for `payload` of `kind` with update counter `sequence`.
    ///
    /// Payloads longer than `u32::MAX` bytes get a saturated length, which `verify` then refuses.
    pub fn for_payload(payload: &[u8], kind: PayloadKind, sequence: u32) -> ImageHeader {
        ImageHeader {
            sequence,
            payload_len: u32::try_from(payload.len()).unwrap_or(u32::MAX),
            payload_crc: crc32(payload),
            kind,
        }
    }

    /// The 32 header bytes, header CRC included.
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut out = [0u8; HEADER_LEN];
        let fields: [(usize, &[u8]); 6] = [
            (0, &MAGIC),
            (4, &VERSION.to_le_bytes()),
            (6, &(HEADER_LEN as u16).to_le_bytes()),
            (8, &self.sequence.to_le_bytes()),
            (12, &self.payload_len.to_le_bytes()),
            (16, &self.payload_crc.to_le_bytes()),
        ];
        for (at, bytes) in fields {
            put(&mut out, at, bytes);
        }
        put(&mut out, 20, &self.kind.code().to_le_bytes());
        let crc = crc32(out.get(..28).unwrap_or(&[]));
        put(&mut out, 28, &crc.to_le_bytes());
        out
    }

    /// Decode and check a header (magic, version, length, header CRC, kind); the payload is not read.
    ///
    /// # Errors
    /// The first check that fails, as an [`ImageError`].
    pub fn decode(slot: &[u8]) -> Result<ImageHeader, ImageError> {
        let Some(head) = slot.get(..HEADER_LEN) else {
            return Err(ImageError::SlotTooSmall { len: slot.len() });
        };
        if head.iter().all(|&b| b == 0xFF) {
            return Err(ImageError::Empty);
        }
        if head.get(..4) != Some(&MAGIC[..]) {
            return Err(ImageError::BadMagic);
        }
        let version = u16_at(head, 4);
        if version != VERSION {
            return Err(ImageError::UnsupportedVersion { found: version });
        }
        let header_len = u16_at(head, 6);
        if usize::from(header_len) != HEADER_LEN {
            return Err(ImageError::BadHeaderLen { found: header_len });
        }
        let stored = u32_at(head, 28);
        let computed = crc32(head.get(..28).unwrap_or(&[]));
        if stored != computed {
            return Err(ImageError::HeaderCrc { stored, computed });
        }
        let code = u16_at(head, 20);
        let kind = PayloadKind::from_code(code).ok_or(ImageError::UnknownKind { found: code })?;
        Ok(ImageHeader {
            sequence: u32_at(head, 8),
            payload_len: u32_at(head, 12),
            payload_crc: u32_at(head, 16),
            kind,
        })
    }
}

/// Check the image at the start of `slot` and return its header and payload.
///
/// # Errors
/// Header errors from [`ImageHeader::decode`], then `PayloadTooLong` or `PayloadCrc`.
pub fn verify(slot: &[u8]) -> Result<(ImageHeader, &[u8]), ImageError> {
    let header = ImageHeader::decode(slot)?;
    let rest = slot.get(HEADER_LEN..).unwrap_or(&[]);
    let too_long = ImageError::PayloadTooLong {
        len: header.payload_len,
        capacity: rest.len(),
    };
    let len = usize::try_from(header.payload_len).map_err(|_| too_long)?;
    let payload = rest.get(..len).ok_or(too_long)?;
    let computed = crc32(payload);
    if computed != header.payload_crc {
        return Err(ImageError::PayloadCrc {
            stored: header.payload_crc,
            computed,
        });
    }
    Ok((header, payload))
}

fn put(out: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(dst) = out.get_mut(at..at + bytes.len()) {
        dst.copy_from_slice(bytes);
    }
}

fn u16_at(bytes: &[u8], at: usize) -> u16 {
    let mut b = [0u8; 2];
    if let Some(src) = bytes.get(at..at + 2) {
        b.copy_from_slice(src);
    }
    u16::from_le_bytes(b)
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    if let Some(src) = bytes.get(at..at + 4) {
        b.copy_from_slice(src);
    }
    u32::from_le_bytes(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(payload: &[u8]) -> [u8; 64] {
        let mut slot = [0xFFu8; 64];
        let h = ImageHeader::for_payload(payload, PayloadKind::Bundle, 7).encode();
        slot[..HEADER_LEN].copy_from_slice(&h);
        slot[HEADER_LEN..HEADER_LEN + payload.len()].copy_from_slice(payload);
        slot
    }

    #[test]
    fn round_trip() {
        let slot = image(b"hello shield");
        let (h, p) = verify(&slot).unwrap();
        assert_eq!(p, b"hello shield");
        assert_eq!(h.sequence, 7);
        assert_eq!(h.kind, PayloadKind::Bundle);
    }

    #[test]
    fn crc32_is_the_zlib_one() {
        // The check value of CRC-32/ISO-HDLC.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn each_error_is_distinct() {
        assert_eq!(verify(&[0u8; 4]), Err(ImageError::SlotTooSmall { len: 4 }));
        assert_eq!(verify(&[0xFFu8; 64]), Err(ImageError::Empty));
        let good = image(b"abc");
        let mut s = good;
        s[0] = b'X';
        assert_eq!(verify(&s), Err(ImageError::BadMagic));
        let mut s = good;
        s[4] = 2;
        assert_eq!(verify(&s), Err(ImageError::UnsupportedVersion { found: 2 }));
        let mut s = good;
        s[6] = 31;
        assert_eq!(verify(&s), Err(ImageError::BadHeaderLen { found: 31 }));
        let mut s = good;
        s[8] ^= 1;
        assert!(matches!(verify(&s), Err(ImageError::HeaderCrc { .. })));
        let mut s = good;
        s[HEADER_LEN] ^= 0x80;
        assert!(matches!(verify(&s), Err(ImageError::PayloadCrc { .. })));
        let big = ImageHeader::for_payload(&[0u8; 40], PayloadKind::Bundle, 1).encode();
        let mut s = good;
        s[..HEADER_LEN].copy_from_slice(&big);
        assert_eq!(
            verify(&s),
            Err(ImageError::PayloadTooLong {
                len: 40,
                capacity: 32
            })
        );
    }
}
