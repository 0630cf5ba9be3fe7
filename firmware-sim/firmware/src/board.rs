//! Memory map of the Cortex-M4 target (QEMU `mps2-an386`), shared by the firmware build, which
//! reads these regions in place, and the host tools that place images there with QEMU's
//! `-device loader,file=...,addr=...`.
//!
//! ```text
//! 0x0000_0000  code (vector table, .text, .rodata), at most 512 KiB (memory.x)
//! 0x0008_0000  job image: bench job or golden vectors (image header + payload), 512 KiB
//! 0x0010_0000  slot A, 1.5 MiB
//! 0x0028_0000  slot B, 1.5 MiB          (end 0x0040_0000: the 4 MiB code SSRAM)
//! 0x2000_0000  RAM, 4 MiB (.data, .bss, stack from the top)
//! ```

/// Address of the job image.
pub const JOB_ADDR: usize = 0x0008_0000;
/// Room for the job image.
pub const JOB_LEN: usize = 0x0008_0000;
/// Address of the two-slot flash image (slot A, then slot B).
pub const SLOTS_ADDR: usize = 0x0010_0000;
/// Size of one slot: 1.5 MiB, enough for an f32 bundle at the paper's size (~1.3 MB).
pub const SLOT_LEN: usize = 0x0018_0000;
