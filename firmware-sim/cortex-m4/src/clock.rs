//! Instruction counting under QEMU.
//!
//! QEMU does not model the DWT cycle counter, but with `-icount shift=0` every instruction
//! advances the virtual clock by exactly 1 ns, and SysTick (clock source = core clock) counts
//! the board's 25 MHz system clock on that virtual time. So one SysTick tick is exactly
//! [`INSNS_PER_TICK`] = 40 instructions, and an interval measured in ticks is an instruction
//! count with a resolution of 40 (calibrated at start-up against a loop of known length,
//! printed as the `CAL` record).

use cortex_m::peripheral::{syst::SystClkSource, SYST};

/// Instructions per SysTick tick under `-icount shift=0` on mps2-an386 (1 ns/insn, 25 MHz tick).
pub const INSNS_PER_TICK: u32 = 40;

const MASK: u32 = 0x00FF_FFFF;

/// Free-running SysTick, counting down from 2^24 - 1 and wrapping.
pub struct Clock {
    syst: SYST,
}

impl Clock {
    /// Start SysTick free-running on the core clock (no interrupt).
    pub fn start(mut syst: SYST) -> Clock {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(MASK);
        syst.clear_current();
        syst.enable_counter();
        Clock { syst }
    }

    /// Current raw tick value (counts down).
    pub fn now(&self) -> u32 {
        let _ = &self.syst;
        SYST::get_current()
    }

    /// Ticks elapsed since `earlier` (one wrap, < 2^24 ticks ≈ 671 M instructions, is handled).
    pub fn ticks_since(&self, earlier: u32) -> u32 {
        earlier.wrapping_sub(self.now()) & MASK
    }

    /// Instructions elapsed since `earlier`.
    pub fn insns_since(&self, earlier: u32) -> u64 {
        u64::from(self.ticks_since(earlier)) * u64::from(INSNS_PER_TICK)
    }
}
