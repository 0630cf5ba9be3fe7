//! The DRPO shield firmware on a Cortex-M4 (QEMU `mps2-an386`).
//!
//! Boots the bundle from the two flash slots (`shield_firmware::board::SLOTS_ADDR`) with the same
//! `shield-firmware` boot code as the simulator, then runs the job image at `shield_firmware::board::JOB_ADDR`
//! (a bench job, `shield_firmware::bench`, a layer bench, `shield_firmware::layer_bench`, or golden vectors, `shield_core::golden`) and prints one record per line over semihosting; the
//! cross test in `tests/tests/` compares them bit for bit with the host. Release builds link
//! `panic-never`: a reachable panic is a link error.
//!
//! Records: `CAL` (instruction-counter check), `BOOT` / `SAFESTOP`, `REC` (one per input:
//! decision bits and instruction counts), `GOLD` / `GOLDEN` (golden replay), `LAYER` (layer bench), `STACK` (high-water mark), `DONE`.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod calibrate;
mod clock;
mod memory;
mod out;
mod stack;

use cortex_m_rt::entry;
use cortex_m_semihosting::debug;
use shield_core::golden::GoldenFile;
use shield_core::{Bundle, Mode};
use shield_firmware::bench::{self, Job, Record};
use shield_firmware::boot::{self, Slot, SlotStatus};
use shield_firmware::image::{self, PayloadKind};

use out::Line;

#[cfg(not(any(debug_assertions, feature = "find-panics")))]
use panic_never as _;

/// Debug builds: report the panic and exit non-zero (release builds cannot reach a panic).
#[cfg(any(debug_assertions, feature = "find-panics"))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    Line::new("PANIC").send();
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::nop();
    }
}

#[entry]
fn main() -> ! {
    stack::paint();
    let Some(p) = cortex_m::Peripherals::take() else {
        finish(false)
    };
    let clock = clock::Clock::start(p.SYST);
    let n = 100_000;
    Line::new("CAL")
        .dec("extra_insns", 2 * u64::from(n))
        .dec("ticks", u64::from(calibrate::ticks_for_2n(&clock, n)))
        .dec("insns_per_tick", u64::from(clock::INSNS_PER_TICK))
        .send();

    let (a, b) = memory::slots();
    let t = clock.now();
    let (report, bundle) = boot::boot(a, b, PayloadKind::Bundle, Bundle::parse);
    let boot_insns = clock.insns_since(t);
    let status = |s: &SlotStatus<_>| match s {
        SlotStatus::Valid { .. } => "valid",
        SlotStatus::Invalid(_) => "refused",
    };
    let Some(bundle) = bundle else {
        Line::new("SAFESTOP")
            .word("a", status(&report.a))
            .word("b", status(&report.b))
            .send();
        finish(false)
    };
    Line::new("BOOT")
        .word(
            "slot",
            if report.chosen == Some(Slot::A) {
                "a"
            } else {
                "b"
            },
        )
        .word("a", status(&report.a))
        .word("b", status(&report.b))
        .hex("crc", bundle.crc())
        .dec("insns", boot_insns)
        .send();

    let ok = match image::verify(memory::job()) {
        Ok((h, payload)) if h.kind == PayloadKind::BenchJob => match Job::decode(payload) {
            Some((job, inputs)) => {
                run_job(&bundle, &job, inputs, &clock);
                true
            }
            None => false,
        },
        Ok((h, payload)) if h.kind == PayloadKind::Golden => {
            replay_golden(&bundle, payload, &clock)
        }
        Ok((h, payload)) if h.kind == PayloadKind::LayerBench => {
            match shield_firmware::layer_bench::decode(payload) {
                Some(seed) => {
                    run_layers(&bundle, seed, &clock);
                    true
                }
                None => false,
            }
        }
        _ => false,
    };
    if !ok {
        Line::new("NOJOB").send();
    }
    Line::new("STACK")
        .dec("bytes", u64::from(stack::high_water()))
        .send();
    finish(ok)
}

fn run_job(bundle: &Bundle<'_>, job: &Job, inputs: &[u8], clock: &clock::Clock) {
    let start = clock.now();
    // A running instruction count from SysTick; the bench measures differences only.
    let mut counter = || clock.insns_since(start);
    let mut sink = |r: &Record| {
        let mut line = Line::new("REC").dec("i", u64::from(r.index));
        line = match r.z_beta {
            Ok(z) => line.hex("z", z.to_bits()),
            Err(_) => line.word("z", "err"),
        };
        line = match &r.decision {
            Ok(d) => line
                .hex_list("act", d.action())
                .hex("k", d.k.to_bits())
                .hex("zd", d.z_beta.to_bits())
                .dec("int", u64::from(d.intervened))
                .dec("cand", u64::from(d.candidates)),
            Err(_) => line.word("act", "err"),
        };
        let act_dim = usize::from(bundle.header().act_dim);
        line.hex_list("sa", r.step_action.get(..act_dim).unwrap_or(&[]))
            .word("src", r.step_source.name())
            .dec("insz", r.insns_z_beta)
            .dec("insf", r.insns_filter)
            .dec("insm", r.insns_main)
            .dec("inss", r.insns_step)
            .send();
    };
    bench::run(bundle, job, inputs, &mut counter, &mut sink);
}

/// The layer bench (`shield_firmware::layer_bench`): one `LAYER` record per layer and block size.
fn run_layers(bundle: &Bundle<'_>, seed: u64, clock: &clock::Clock) {
    let start = clock.now();
    let mut counter = || clock.insns_since(start);
    let mut sink = |r: &shield_firmware::layer_bench::LayerRecord| {
        Line::new("LAYER")
            .dec("net", u64::from(r.net))
            .dec("l", u64::from(r.layer))
            .dec("b", u64::from(r.lanes))
            .dec("in", u64::from(r.n_in))
            .dec("out", u64::from(r.n_out))
            .dec("ins", r.insns)
            .hex("chk", r.check)
            .send();
    };
    shield_firmware::layer_bench::run(bundle, seed, &mut counter, &mut sink);
}

/// Replay golden vectors record by record (`z_beta`, the filter's decision and, in version-2
/// files, the main policy's action): `GOLD` per record (match and instructions), then `GOLDEN`
/// with the file version and the totals. Returns whether every record matched bit for bit.
fn replay_golden(bundle: &Bundle<'_>, bytes: &[u8], clock: &clock::Clock) -> bool {
    let file = match GoldenFile::parse(bytes) {
        Ok(f) => f,
        Err(_) => {
            Line::new("GOLDEN").word("error", "parse").send();
            return false;
        }
    };
    if file.bundle_crc != bundle.crc() {
        Line::new("GOLDEN").word("error", "bundle-crc").send();
        return false;
    }
    let mut matched = 0u64;
    let mut i = 0u64;
    for rec in file.records() {
        let t = clock.now();
        let ok = rec.replay(bundle).is_ok();
        let insns = clock.insns_since(t);
        matched += u64::from(ok);
        Line::new("GOLD")
            .dec("i", i)
            .dec("ok", u64::from(ok))
            .dec("eval", u64::from(rec.mode == Mode::Eval))
            .dec("cand", u64::from(rec.decision.candidates))
            .dec("ins", insns)
            .send();
        i += 1;
    }
    Line::new("GOLDEN")
        .dec("version", u64::from(file.version))
        .dec("records", i)
        .dec("matched", matched)
        .send();
    i > 0 && matched == i && i == u64::from(file.count)
}

fn finish(ok: bool) -> ! {
    Line::new("DONE")
        .word("ok", if ok { "1" } else { "0" })
        .send();
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::nop();
    }
}
