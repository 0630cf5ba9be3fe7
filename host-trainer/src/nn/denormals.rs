//! Flush-to-zero (FTZ) and denormals-are-zero (DAZ) for the calling thread.
//!
//! Why: tiny Adam moments and weights become subnormal late in a run, and every SSE/AVX operation on a
//! subnormal takes a microcode assist (~100 cycles), which halved the reference PyTorch replica's
//! speed (figures: docs/algorithm.md, "Numerics"). FTZ/DAZ live in the per-thread MXCSR register, so they must be set on the
//! main thread AND on every worker thread ([`Pool`](super::Pool) does it for its workers).
//!
//! This is the one `unsafe` register access in the crate (allowed in host-trainer, never in
//! shield-core). Arithmetic differs from IEEE only for results below 1.18e-38, which the networks
//! never need; a run is deterministic either way as long as every thread uses the same mode.

/// MXCSR bit 15: results that would be subnormal become zero.
#[cfg(target_arch = "x86_64")]
const FTZ: u32 = 1 << 15;
/// MXCSR bit 6: subnormal inputs are read as zero.
#[cfg(target_arch = "x86_64")]
const DAZ: u32 = 1 << 6;

/// Turns FTZ and DAZ on for the calling thread. Returns `true` where supported (x86_64), `false`
/// elsewhere (no change).
pub fn flush_denormals() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let csr = read_mxcsr() | FTZ | DAZ;
        write_mxcsr(csr);
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether FTZ and DAZ are both on for the calling thread (`false` off x86_64).
pub fn denormals_flushed() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        read_mxcsr() & (FTZ | DAZ) == (FTZ | DAZ)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut csr: u32 = 0;
    // SAFETY: `stmxcsr` stores the 32-bit MXCSR register to the given, valid, writable address.
    unsafe {
        core::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
    }
    csr
}

#[cfg(target_arch = "x86_64")]
fn write_mxcsr(csr: u32) {
    // SAFETY: `ldmxcsr` loads MXCSR from a valid address; we only ever add the FTZ and DAZ bits to
    // the current value, which changes rounding of subnormals and nothing else (no exceptions unmasked).
    unsafe {
        core::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly, preserves_flags));
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    #[test]
    fn flushing_turns_subnormal_products_into_zero() {
        // Runs on its own thread, so the test harness's other threads are unaffected.
        std::thread::spawn(|| {
            let tiny = std::hint::black_box(1e-30f32);
            let before = std::hint::black_box(tiny) * std::hint::black_box(1e-10f32);
            assert!(
                before > 0.0 && before < f32::MIN_POSITIVE,
                "subnormal without FTZ"
            );
            assert!(flush_denormals());
            assert!(denormals_flushed());
            let after = std::hint::black_box(tiny) * std::hint::black_box(1e-10f32);
            assert_eq!(after, 0.0);
        })
        .join()
        .unwrap();
    }
}
