//! Stack high-water mark: paint the unused stack with a pattern at start-up, scan for the lowest
//! overwritten word at the end. The only `unsafe` in the firmware: raw reads and writes of the
//! region between the end of `.bss` (cortex-m-rt's `__sheap`) and the current stack pointer,
//! which no Rust object occupies while we paint.
#![allow(unsafe_code)]

const PATTERN: u32 = 0xDEAD_BEEF;
/// How far below the current stack pointer we paint (and so the largest mark we can see).
pub const PAINT_BYTES: u32 = 256 * 1024;

extern "C" {
    static __sheap: u32;
    static _stack_start: u32;
}

fn bounds() -> (u32, u32) {
    let heap = core::ptr::addr_of!(__sheap) as u32;
    let top = core::ptr::addr_of!(_stack_start) as u32;
    (heap, top)
}

/// Lowest painted address: `PAINT_BYTES` below the stack top, never below the end of `.bss`.
fn low_end() -> u32 {
    let (heap, top) = bounds();
    (top.saturating_sub(PAINT_BYTES).max(heap) + 3) & !3
}

/// Paint from `PAINT_BYTES` below the stack top (not below `.bss`) up to 64 bytes under SP.
#[inline(never)]
pub fn paint() {
    let sp = cortex_m::register::msp::read();
    let mut p = low_end();
    let end = sp.saturating_sub(64) & !3;
    while p < end {
        // SAFETY: [low_end, sp - 64) lies between the end of .bss and the live stack; nothing
        // references it, and it is word-aligned RAM.
        unsafe { core::ptr::write_volatile(p as *mut u32, PATTERN) };
        p += 4;
    }
}

/// Bytes of stack used at the deepest point since [`paint`] (measured from the stack top).
#[inline(never)]
pub fn high_water() -> u32 {
    let sp = cortex_m::register::msp::read();
    let (_, top) = bounds();
    let mut p = low_end();
    while p < sp {
        // SAFETY: the same painted, word-aligned region as in `paint`, read only.
        let v = unsafe { core::ptr::read_volatile(p as *const u32) };
        if v != PATTERN {
            break;
        }
        p += 4;
    }
    top.saturating_sub(p)
}
