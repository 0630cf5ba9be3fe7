//! Check [`crate::clock::INSNS_PER_TICK`] against loops of known length: `n` iterations of a
//! 2-instruction loop and of a 4-instruction loop differ by exactly `2n` instructions.
#![allow(unsafe_code)]

use crate::clock::Clock;

#[inline(never)]
fn loop2(n: u32) {
    // SAFETY: register-only loop, no memory access; `n` is consumed.
    unsafe {
        core::arch::asm!("1:", "subs {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack));
    }
}

#[inline(never)]
fn loop4(n: u32) {
    // SAFETY: as in `loop2`.
    unsafe {
        core::arch::asm!("1:", "nop", "nop", "subs {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack));
    }
}

/// Ticks for `2n` extra instructions (the 4-loop minus the 2-loop), to compare with `2n / INSNS_PER_TICK`.
pub fn ticks_for_2n(clock: &Clock, n: u32) -> u32 {
    let t = clock.now();
    loop2(n);
    let a = clock.ticks_since(t);
    let t = clock.now();
    loop4(n);
    let b = clock.ticks_since(t);
    b.saturating_sub(a)
}
