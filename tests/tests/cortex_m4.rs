//! Issue 5, part 5: the same firmware on an emulated Cortex-M4. Builds `firmware-sim/cortex-m4`
//! for thumbv7em-none-eabihf (release, linked with panic-never), runs it under
//! `qemu-system-arm -machine mps2-an386 -icount shift=0` with the bundle slots and a job placed
//! in its flash, and asserts that every decision is bit-identical to the host build. Prints the
//! instruction counts, section sizes and stack high-water mark (the README's figures).
//!
//! Without QEMU or the target the tests print why they were skipped and pass; CI installs both.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use firmware_sim::m4::{self, M4Record, Spread};
use firmware_sim::synthetic::{self, Certify, Synthetic};
use shield_core::golden::GoldenFile;
use shield_core::Bundle;
use shield_firmware::bench::{self, Job, Record};
use shield_firmware::boot::Slot;
use shield_firmware::image::PayloadKind;
use tasks::TaskId;

/// Print past the test harness's capture, so skips and figures show in a plain `cargo test`.
fn say(msg: &str) {
    let _ = writeln!(std::io::stderr(), "{msg}");
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The release build with panic-never: `Ok(elf)`, or `Err(cargo's stderr)`.
fn release_build() -> &'static Result<PathBuf, String> {
    static BUILD: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    BUILD.get_or_init(|| m4::build(&workspace(), &[]).map_err(|e| format!("{e:#}")))
}

/// An ELF to measure: the panic-never build, or (if that link fails) the same code with a
/// reporting panic handler, so the bit-identity check still runs.
fn measured_elf() -> Option<PathBuf> {
    if let Some(why) = m4::missing_tools() {
        say(&format!("cortex-m4 test SKIPPED: {why}"));
        return None;
    }
    match release_build() {
        Ok(elf) => Some(elf.clone()),
        Err(_) => {
            say("cortex-m4: the panic-never link failed (see cortex_m4_release_links_with_panic_never); measuring the find-panics build");
            Some(m4::build(&workspace(), &["find-panics"]).expect("Cortex-M4 build (find-panics)"))
        }
    }
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("cortex-m4-{}-{name}", std::process::id()))
}

/// Slots: `bundle` in slot A (sequence 1) and, in slot B, a newer copy with one flipped bit, so
/// the device's boot must refuse B and boot A.
fn slots_file(name: &str, bundle: &[u8]) -> PathBuf {
    let mut flash = m4::slots_flash();
    flash
        .write_image(Slot::A, bundle, PayloadKind::Bundle, 1)
        .unwrap();
    flash
        .write_image(Slot::B, bundle, PayloadKind::Bundle, 2)
        .unwrap();
    let b = flash.slot_range(Slot::B).start;
    flash.bytes_mut()[b + 100] ^= 0x10;
    let path = tmp(&format!("{name}-slots.img"));
    std::fs::write(&path, flash.bytes()).unwrap();
    path
}

fn run(elf: &Path, name: &str, bundle: &[u8], kind: PayloadKind, payload: &[u8]) -> Vec<M4Record> {
    let slots = slots_file(name, bundle);
    let job = tmp(&format!("{name}-job.img"));
    std::fs::write(&job, m4::job_image(kind, payload)).unwrap();
    let out = m4::run_qemu(elf, &slots, &job, Duration::from_secs(300)).unwrap();
    let _ = std::fs::remove_file(slots);
    let _ = std::fs::remove_file(job);
    let recs = m4::parse(&out);
    let boot = recs.iter().find(|r| r.tag == "BOOT").expect("BOOT record");
    assert_eq!(
        boot.get("slot"),
        "a",
        "{name}: the corrupted newer slot b booted"
    );
    assert_eq!(boot.get("b"), "refused");
    let done = recs.iter().find(|r| r.tag == "DONE").unwrap();
    assert_eq!(
        done.get("ok"),
        "1",
        "{name}: firmware reported failure:\n{out}"
    );
    recs
}

fn one<'a>(recs: &'a [M4Record], tag: &str) -> &'a M4Record {
    recs.iter()
        .find(|r| r.tag == tag)
        .unwrap_or_else(|| panic!("no {tag} record"))
}

#[test]
fn cortex_m4_release_links_with_panic_never() {
    if let Some(why) = m4::missing_tools() {
        say(&format!("cortex-m4 panic-never test SKIPPED: {why}"));
        return;
    }
    if let Err(e) = release_build() {
        let tail: Vec<&str> = e
            .lines()
            .filter(|l| l.contains("panic") || l.contains("referenced"))
            .collect();
        panic!(
            "the release firmware does not link with panic-never: some code keeps a panic reachable.\n{}\n\
             Find it with `cargo build --release --features find-panics` in firmware-sim/cortex-m4 and \
             `arm-none-eabi-objdump -dC` (look for calls to core::panicking); see firmware-sim/README.md.",
            tail.join("\n")
        );
    }
}

#[test]
fn cortex_m4_replays_the_golden_vectors_bit_for_bit() {
    let Some(elf) = measured_elf() else { return };
    let ws = workspace();
    let bundle = std::fs::read(ws.join("weights/golden-v1.bin")).unwrap();
    let golden = std::fs::read(ws.join("weights/golden-v1.golden")).unwrap();
    let file = GoldenFile::parse(&golden).unwrap();
    let recs = run(&elf, "golden", &bundle, PayloadKind::Golden, &golden);
    let summary = one(&recs, "GOLDEN");
    assert_eq!(summary.num("records"), u64::from(file.count));
    assert_eq!(
        summary.num("matched"),
        u64::from(file.count),
        "records differ on the Cortex-M4"
    );
    let golds: Vec<&M4Record> = recs.iter().filter(|r| r.tag == "GOLD").collect();
    let eval = Spread::of(
        golds
            .iter()
            .filter(|r| r.num("eval") == 1)
            .map(|r| r.num("ins")),
    );
    let train = Spread::of(
        golds
            .iter()
            .filter(|r| r.num("eval") == 0)
            .map(|r| r.num("ins")),
    );
    say(&format!(
        "cortex-m4 golden-v1 (int8): {} records bit-identical; instructions per record (z_beta + filter): \
         Eval min {} / mean {:.0} / max {}, Train min {} / mean {:.0} / max {}; stack {} bytes",
        file.count, eval.min, eval.mean, eval.max, train.min, train.mean, train.max,
        one(&recs, "STACK").num("bytes")
    ));
}

/// One synthetic-bundle bench scenario: returns the per-input records of the host and the M4.
fn bench_case(
    elf: &Path,
    name: &str,
    s: &Synthetic,
    count: u32,
) -> (Vec<Record>, Vec<M4Record>, u64) {
    let bytes = synthetic::bundle(s);
    let bundle = Bundle::parse(&bytes).unwrap();
    let job = Job {
        count,
        with_main: true,
        seed: 42,
    };
    let mut host = Vec::new();
    bench::run(&bundle, &job, &mut || 0, &mut |r| host.push(*r));
    let recs = run(elf, name, &bytes, PayloadKind::BenchJob, &job.encode());
    m4::compare_bench(&host, usize::from(bundle.header().act_dim), &recs)
        .unwrap_or_else(|e| panic!("{name}: {e:#}"));
    let worst_macs = u64::from(bundle.macs_per_eval_worst()) + u64::from(bundle.macs_per_policy());
    (host, recs, worst_macs)
}

#[test]
fn cortex_m4_bench_decisions_are_bit_identical_and_counted() {
    let Some(elf) = measured_elf() else { return };
    let sizes = m4::sizes(&elf).unwrap();
    let mut lines = vec![format!(
        "cortex-m4 sizes: .text {} B, .rodata {} B, .data {} B, .bss {} B (code = .text + .rodata = {} B; target <= 65536)",
        sizes.text, sizes.rodata, sizes.data, sizes.bss, sizes.text + sizes.rodata
    )];
    lines.push("| bundle | z_beta MACs | insns / z_beta (min/mean/max) | insns / filter (min/mean/max) | insns / main π | insns / control step (min/mean/max) | worst-case MACs / step | insns/MAC |".into());
    let mut worst_64 = 0;
    for (name, hidden, certify, count) in [
        ("h64-mixed", 64u16, Certify::Mixed, 40u32),
        ("h64-all-unsafe", 64, Certify::AllUnsafe, 10),
        ("h256-mixed", 256, Certify::Mixed, 10),
        ("h256-all-unsafe", 256, Certify::AllUnsafe, 4),
    ] {
        let s = Synthetic {
            hidden,
            certify,
            ..Synthetic::new(TaskId::CartpoleMove)
        };
        let (host, recs, worst_macs) = bench_case(&elf, name, &s, count);
        let cal = one(&recs, "CAL");
        // 2n extra instructions must read as 2n, within one tick (the counter's resolution).
        let measured = cal.num("ticks") * cal.num("insns_per_tick");
        assert!(
            measured.abs_diff(cal.num("extra_insns")) <= cal.num("insns_per_tick"),
            "SysTick does not count 40 instructions per tick under -icount shift=0: {measured} for {}",
            cal.num("extra_insns")
        );
        let r: Vec<&M4Record> = recs.iter().filter(|r| r.tag == "REC").collect();
        let z = Spread::of(r.iter().map(|r| r.num("insz")));
        let f = Spread::of(r.iter().map(|r| r.num("insf")));
        let m = Spread::of(r.iter().map(|r| r.num("insm")));
        let step = Spread::of(r.iter().map(|r| r.num("inss")));
        let worst = step.max;
        let bytes = synthetic::bundle(&s);
        let z_macs = u64::from(Bundle::parse(&bytes).unwrap().macs_per_z_beta());
        if certify == Certify::AllUnsafe {
            // Nothing passes: every input scans all N + 1 candidates.
            assert!(host
                .iter()
                .all(|h| h.decision.as_ref().unwrap().candidates == s.line_search_n + 1));
            if hidden == 64 {
                worst_64 = worst;
            }
        }
        lines.push(format!(
            "| {name} | {z_macs} | {} / {:.0} / {} | {} / {:.0} / {} | {:.0} | {} / {:.0} / {} | {worst_macs} | {:.2} |",
            z.min, z.mean, z.max, f.min, f.mean, f.max, m.mean, step.min, step.mean, step.max,
            worst as f64 / worst_macs as f64
        ));
        lines.push(format!(
            "  (stack high-water {} bytes)",
            one(&recs, "STACK").num("bytes")
        ));
    }
    // The shipped Cartpole-Move bundle, once the lead has put it in weights/.
    let shipped = workspace().join("weights/cartpole-move.bin");
    if let Ok(bytes) = std::fs::read(&shipped) {
        let bundle = Bundle::parse(&bytes).unwrap();
        let job = Job {
            count: 20,
            with_main: true,
            seed: 42,
        };
        let mut host = Vec::new();
        bench::run(&bundle, &job, &mut || 0, &mut |r| host.push(*r));
        let recs = run(
            &elf,
            "shipped",
            &bytes,
            PayloadKind::BenchJob,
            &job.encode(),
        );
        m4::compare_bench(&host, usize::from(bundle.header().act_dim), &recs).unwrap();
        let r: Vec<&M4Record> = recs.iter().filter(|r| r.tag == "REC").collect();
        let step = Spread::of(r.iter().map(|r| r.num("inss")));
        lines.push(format!(
            "| weights/cartpole-move.bin | {} | | | | {} / {:.0} / {} | | |",
            bundle.macs_per_z_beta(),
            step.min,
            step.mean,
            step.max
        ));
    }
    for l in &lines {
        say(l);
    }
    assert!(worst_64 > 0);
}
