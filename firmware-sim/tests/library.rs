//! Library functions behind the command line that need no QEMU: the Cortex-M4 job of `m4`, its
//! report, and the frames a replay sends.

use firmware_sim::m4::{self, BenchFigures, Sizes, Spread};

fn figures() -> BenchFigures {
    let s = |min, mean, max| Spread { min, mean, max };
    BenchFigures {
        z_beta_macs: 1234,
        worst_macs: 56789,
        z_beta: s(10, 11.4, 12),
        filter: s(20, 21.6, 22),
        main: s(30, 31.0, 32),
        step: s(40, 41.5, 43),
        stack: 2048,
        calibrated: true,
        boot: ("a".into(), "valid".into()),
    }
}

#[test]
fn the_m4_bench_job_draws_its_inputs_on_the_device_with_the_main_policy() {
    let job = m4::bench_job(20, 42);
    assert_eq!(
        (job.count, job.with_main, job.seed, job.explicit),
        (20, true, 42, false)
    );
    // What the firmware decodes from the job region: the same job, no explicit inputs after it.
    let bytes = job.encode();
    let (back, rest) = shield_firmware::bench::Job::decode(&bytes).expect("decodes");
    assert_eq!(
        (back.count, back.with_main, back.seed, back.explicit),
        (20, true, 42, false)
    );
    assert!(rest.is_empty());
}

#[test]
fn the_m4_report_and_replay_line() {
    let sizes = Sizes {
        text: 1,
        rodata: 2,
        data: 3,
        bss: 4,
    };
    let r = m4::bench_report(20, &figures(), &sizes);
    assert_eq!(
        r,
        "Cortex-M4 (QEMU mps2-an386, -icount shift=0): 20 inputs, decisions bit-identical to the host\n\
         | | min | mean | max |\n|---|---|---|---|\n\
         | insns / z_beta | 10 | 11 | 12 |\n\
         | insns / filter | 20 | 22 | 22 |\n\
         | insns / main policy | 30 | 31 | 32 |\n\
         | insns / control step | 40 | 42 | 43 |\n\
         z_beta MACs 1234, worst-case MACs / step 56789; target <= 1400000 instructions / step\n\
         .text 1 B, .rodata 2 B, .data 3 B, .bss 4 B, stack high-water 2048 B\n"
    );
    assert_eq!(
        m4::replay_line(7, &figures(), true),
        "Cortex-M4 (QEMU, measured, find-panics build): 7 steps of episode 0 replayed bit-identically; instructions / control step min 40 / mean 42 / max 43 (target <= 1400000)"
    );
    assert!(
        m4::replay_line(7, &figures(), false).starts_with("Cortex-M4 (QEMU, measured): 7 steps")
    );
    assert_eq!(
        m4::panic_lines("a\nundefined symbol: panic_bounds\nb\ncore::panicking\n"),
        "undefined symbol: panic_bounds\ncore::panicking"
    );
}
