//! CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), the checksum at the end of a bundle.
//!
//! Hand-written (a 1 KiB table built at compile time) rather than the `crc` crate so the parser's
//! only dependencies stay the ones the project named; same check value as zlib's `crc32`.

const TABLE: [u32; 256] = build_table();

const fn build_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        #[allow(clippy::indexing_slicing)] // const fn, i < 256: checked at compile time
        {
            table[i] = c;
        }
        i += 1;
    }
    table
}

/// CRC-32 of `bytes` (initial value and final xor `0xFFFF_FFFF`).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        let idx = ((c ^ u32::from(b)) & 0xFF) as u8;
        c = TABLE.get(usize::from(idx)).copied().unwrap_or(0) ^ (c >> 8);
    }
    c ^ 0xFFFF_FFFF
}

#[cfg(test)]
mod tests {
    #[test]
    fn check_value() {
        // The standard CRC-32 check value.
        assert_eq!(super::crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(super::crc32(b""), 0);
    }
}
