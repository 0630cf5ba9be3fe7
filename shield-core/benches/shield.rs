//! Time per call at the paper's size (obs 27, act 2, hidden 256, 4 constraint rows), int8 and f32,
//! one core. Prints figures, asserts nothing: `cargo bench -p shield-core --bench shield`.

#[path = "../tests/support/mod.rs"]
mod support;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shield_core::{Bundle, LineSearch, Mode};
use std::hint::black_box;
use std::time::Instant;
use support::{Owned, Spec, Synth};

/// CPU time this thread has run, in seconds (Linux `schedstat`; the machine is shared, so time
/// spent descheduled must not count). Falls back to wall time elsewhere.
fn cpu_now(wall0: Instant) -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .map(|ns| ns as f64 * 1e-9)
        .unwrap_or_else(|| wall0.elapsed().as_secs_f64())
}

/// Minimum over 7 rounds of the mean CPU time per call (µs), each round ~`budget_ms` long.
/// (Minimum, not median: on a shared machine interference only ever adds time.)
fn time_us(budget_ms: f64, mut f: impl FnMut()) -> f64 {
    let w = Instant::now();
    // Calibrate on wall time (schedstat only advances at scheduler events).
    f();
    let once = w.elapsed().as_secs_f64().max(1e-7);
    let iters = ((budget_ms / 1e3 / once) as usize).clamp(3, 1_000_000);
    (0..7)
        .map(|_| {
            let t = cpu_now(w);
            for _ in 0..iters {
                f();
            }
            (cpu_now(w) - t) * 1e6 / iters as f64
        })
        .fold(f64::INFINITY, f64::min)
}

fn bundle_bytes(o: &Owned, threshold: f32) -> Vec<u8> {
    let mut o = o.clone();
    // Far below any certificate: the switch always intervenes, the line search scans every
    // candidate (the worst case).
    o.header.train_threshold = threshold;
    o.header.eval_threshold = threshold;
    o.to_bytes()
}

fn bench(name: &str, o: &Owned, s: &Synth) {
    let bytes = bundle_bytes(o, -1e30);
    let b = Bundle::parse(&bytes).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let obs = s.random_obs(&mut rng);
    let act = s.random_act(&mut rng);
    let n = u32::from(b.header().line_search_n) + 1;
    let d = b.filter(&obs, &act, Mode::Eval).unwrap();
    assert_eq!(
        u32::from(d.candidates),
        n,
        "worst case must scan all candidates"
    );

    let z = |how| {
        time_us(150.0, || {
            black_box(
                b.z_beta_with(black_box(&obs), black_box(&act), how)
                    .unwrap(),
            );
        })
    };
    let z_ref = z(LineSearch::Scratch);
    let z_fast = z(LineSearch::Blocked);
    let train = time_us(150.0, || {
        black_box(
            b.filter(black_box(&obs), black_box(&act), Mode::Train)
                .unwrap(),
        );
    });
    let mut a_h = vec![0.0f32; act.len()];
    let pol = time_us(150.0, || {
        b.shield_action(black_box(&obs), &mut a_h).unwrap();
        black_box(&a_h);
    });
    let eval = |how| {
        time_us(300.0, || {
            black_box(
                b.filter_with(black_box(&obs), black_box(&act), Mode::Eval, how)
                    .unwrap(),
            );
        })
    };
    let (e_scratch, e_reuse, e_blocked) = (
        eval(LineSearch::Scratch),
        eval(LineSearch::Reuse),
        eval(LineSearch::Blocked),
    );
    // f32: the same filter with the weights pre-transposed into caller-owned memory.
    let mut panel_buf = vec![0.0f32; b.f32_panels_len()];
    let panels = b.f32_panels(&mut panel_buf);
    let e_panels = panels.as_ref().map(|p| {
        let d = b.filter_with_panels(&obs, &act, Mode::Eval, p).unwrap();
        assert!(d.same_bits(&b.filter(&obs, &act, Mode::Eval).unwrap()));
        time_us(300.0, || {
            black_box(
                b.filter_with_panels(black_box(&obs), black_box(&act), Mode::Eval, p)
                    .unwrap(),
            );
        })
    });
    let macs_z = b.macs_per_z_beta();
    let macs_train = macs_z + b.macs_per_policy();
    let macs_eval_scratch = b.macs_per_policy() + n * macs_z;
    let macs_eval = b.macs_per_eval_worst();
    println!("== {name} (bundle {} bytes) ==", bytes.len());
    println!("| call | MACs | time/call (µs) | MMAC/s |");
    println!("| --- | ---: | ---: | ---: |");
    let row = |what: &str, macs: u32, us: f64| {
        println!(
            "| {what} | {macs} | {us:.2} | {:.0} |",
            f64::from(macs) / us
        );
    };
    row("z_beta, reference kernels", macs_z, z_ref);
    row("z_beta, fast kernels", macs_z, z_fast);
    row("Train filter (switches: z_beta + pi_h)", macs_train, train);
    row("shield_action (pi_h)", b.macs_per_policy(), pol);
    row(
        "Eval worst case, scratch (reference)",
        macs_eval_scratch,
        e_scratch,
    );
    row("Eval worst case, first-layer reuse", macs_eval, e_reuse);
    row("Eval worst case, reuse + blocked", macs_eval, e_blocked);
    if let Some(e) = e_panels {
        row(
            "Eval worst case, reuse + blocked + f32 panels (filter_with_panels)",
            macs_eval,
            e,
        );
    }
    println!(
        "speed-up over scratch: reuse {:.2}x, reuse + blocked {:.2}x (MAC ratio of reuse {:.3})",
        e_scratch / e_reuse,
        e_scratch / e_blocked,
        f64::from(macs_eval_scratch) / f64::from(macs_eval)
    );
    println!(
        "worst-case Eval filter {e_blocked:.1} us, target <= 100 us (issue 13): {} (accelerated kernels: {})",
        if e_blocked <= 100.0 { "met" } else { "NOT met" },
        if shield_kernels::accelerated() { "yes" } else { "no, portable loops" }
    );
    if let Some(e) = e_panels {
        println!(
            "worst-case Eval filter with f32 panels ({:.0} KiB owned by the caller) {e:.1} us, target <= 100 us (issue 13): {}",
            (panel_buf.len() * 4) as f64 / 1024.0,
            if e <= 100.0 { "met" } else { "NOT met" },
        );
    }
}

fn main() {
    let s = Synth::new(&Spec::paper(1));
    println!(
        "size_of::<Bundle>() = {} bytes on this target (host {}-bit)",
        std::mem::size_of::<Bundle>(),
        usize::BITS
    );
    bench("int8 (double rounding)", &s.int8_owned(128), &s);
    bench("f32", &s.f32_owned(), &s);
}
