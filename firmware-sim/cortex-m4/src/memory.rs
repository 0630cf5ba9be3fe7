//! The board memory the firmware reads in place: the two bundle slots and the job image, put
//! into the code SSRAM ("flash") by QEMU's `-device loader`. Weights are never copied to RAM.
#![allow(unsafe_code)]

use shield_firmware::board::{JOB_ADDR, JOB_LEN, SLOTS_ADDR, SLOT_LEN};

/// A read-only view of board memory at `addr`.
fn region(addr: usize, len: usize) -> &'static [u8] {
    // SAFETY: [addr, addr + len) lies inside the 4 MiB SSRAM1 of mps2-an386 (see memory.x), above
    // the 512 KiB the linker may use for code, so no Rust object aliases it; nothing writes it
    // after QEMU's loader filled it before reset, so a shared 'static slice is sound.
    unsafe { core::slice::from_raw_parts(addr as *const u8, len) }
}

/// Slot A and slot B.
pub fn slots() -> (&'static [u8], &'static [u8]) {
    (
        region(SLOTS_ADDR, SLOT_LEN),
        region(SLOTS_ADDR + SLOT_LEN, SLOT_LEN),
    )
}

/// The job image region.
pub fn job() -> &'static [u8] {
    region(JOB_ADDR, JOB_LEN)
}
