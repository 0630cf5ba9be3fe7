//! Issue 5, part 5: the same firmware on an emulated Cortex-M4. Builds `firmware-sim/cortex-m4`
//! for thumbv7em-none-eabihf (release, linked with panic-never), runs it under
//! `qemu-system-arm -machine mps2-an386 -icount shift=0` with the bundle slots and a job placed
//! in its flash, and asserts that every decision is bit-identical to the host build. Prints the
//! instruction counts, section sizes and stack high-water mark (the README's figures).
//!
//! Without QEMU or the target the tests print why they were skipped and pass; CI installs both.

use std::path::PathBuf;

use cross_tests::{say, workspace};
use std::sync::OnceLock;

use firmware_sim::m4::{self, M4Record, Spread};
use firmware_sim::synthetic::{self, Certify, Synthetic};
use shield_core::golden::GoldenFile;
use shield_firmware::bench::Job;
use shield_firmware::image::PayloadKind;
use tasks::TaskId;

/// The ELF to measure and, if the panic-never link failed, its error (built once per test binary).
fn build() -> &'static Result<(PathBuf, Option<String>), String> {
    static BUILD: OnceLock<Result<(PathBuf, Option<String>), String>> = OnceLock::new();
    BUILD.get_or_init(|| m4::build_for_measuring(&workspace()).map_err(|e| format!("{e:#}")))
}

/// The ELF, or `None` (with the reason printed) where the tools are missing.
fn elf() -> Option<PathBuf> {
    if let Some(why) = m4::missing_tools() {
        say(&format!("cortex-m4 test SKIPPED: {why}"));
        return None;
    }
    let (elf, link_error) = build().as_ref().expect("Cortex-M4 build");
    if link_error.is_some() {
        say("cortex-m4: the panic-never link failed (see cortex_m4_release_links_with_panic_never); measuring the find-panics build");
    }
    Some(elf.clone())
}

#[test]
fn cortex_m4_release_links_with_panic_never() {
    if let Some(why) = m4::missing_tools() {
        say(&format!("cortex-m4 panic-never test SKIPPED: {why}"));
        return;
    }
    let (_, link_error) = build().as_ref().expect("Cortex-M4 build");
    if let Some(e) = link_error {
        let lines: Vec<&str> = e
            .lines()
            .filter(|l| l.contains("panic") || l.contains("referenced"))
            .collect();
        panic!(
            "the release firmware does not link with panic-never: some code keeps a panic reachable.\n{}\n\
             Find it with `cargo build --release --features find-panics` in firmware-sim/cortex-m4 and \
             `arm-none-eabi-objdump -dC` (calls to core::panicking); see firmware-sim/README.md.",
            lines.join("\n")
        );
    }
}

/// Every committed golden file and its bundle (`weights/README-golden.md`).
const GOLDEN_FILES: [(&str, &str, &str); 6] = [
    ("golden-v1.bin", "golden-v1.golden", "int8, double rounding"),
    (
        "golden-v1.bin",
        "golden-v1-main.golden",
        "int8, double rounding, main policy",
    ),
    (
        "golden-v1-f32.bin",
        "golden-v1-f32.golden",
        "f32, main policy",
    ),
    (
        "golden-v1-ties-double.bin",
        "golden-v1-ties-double.golden",
        "int8, double rounding, linear layer with ties, main policy",
    ),
    (
        "golden-v1-ties-single.bin",
        "golden-v1-ties-single.golden",
        "int8, single rounding, linear layer with ties, main policy",
    ),
    (
        "golden-v1-zero.bin",
        "golden-v1-zero.golden",
        "int8, zero ReLU outputs reach z_beta, main policy",
    ),
];

#[test]
fn cortex_m4_replays_the_golden_vectors_bit_for_bit() {
    let Some(elf) = elf() else { return };
    let ws = workspace();
    for (bundle_name, golden_name, what) in GOLDEN_FILES {
        let bundle = std::fs::read(ws.join("weights").join(bundle_name)).unwrap();
        let golden = std::fs::read(ws.join("weights").join(golden_name)).unwrap();
        let file = GoldenFile::parse(&golden).unwrap();
        // Slot b holds a newer, corrupted copy: the device must refuse it and boot slot a.
        let recs = m4::run_job(
            &elf,
            golden_name.trim_end_matches(".golden"),
            &bundle,
            true,
            PayloadKind::Golden,
            &golden,
        )
        .unwrap();
        let one = |tag: &str| recs.iter().find(|r| r.tag == tag).unwrap();
        assert_eq!(one("BOOT").get("slot"), "a");
        assert_eq!(one("BOOT").get("b"), "refused");
        assert_eq!(one("GOLDEN").num("version"), u64::from(file.version));
        assert_eq!(one("GOLDEN").num("records"), u64::from(file.count));
        assert_eq!(
            one("GOLDEN").num("matched"),
            u64::from(file.count),
            "{golden_name}: records differ on the Cortex-M4"
        );
        let golds: Vec<&M4Record> = recs.iter().filter(|r| r.tag == "GOLD").collect();
        let by_mode = |eval: u64| {
            Spread::of(
                golds
                    .iter()
                    .filter(|r| r.num("eval") == eval)
                    .map(|r| r.num("ins")),
            )
        };
        let (e, t) = (by_mode(1), by_mode(0));
        let parts = if file.version >= 2 {
            "z_beta + filter + main"
        } else {
            "z_beta + filter"
        };
        say(&format!(
            "cortex-m4 {golden_name} (v{}, {what}): {} records bit-identical; instructions per record \
             ({parts}): Eval min {} / mean {:.0} / max {}, Train min {} / mean {:.0} / max {}; stack {} bytes",
            file.version,
            file.count,
            e.min,
            e.mean,
            e.max,
            t.min,
            t.mean,
            t.max,
            one("STACK").num("bytes")
        ));
    }
}

#[test]
fn cortex_m4_bench_decisions_are_bit_identical_and_counted() {
    let Some(elf) = elf() else { return };
    let sizes = m4::sizes(&elf).unwrap();
    say(&format!(
        "cortex-m4 sizes: .text {} B, .rodata {} B, .data {} B, .bss {} B (code = .text + .rodata = {} B; target <= 65536)",
        sizes.text, sizes.rodata, sizes.data, sizes.bss, sizes.text + sizes.rodata
    ));
    say("| bundle | z_beta MACs | insns / z_beta (min/mean/max) | insns / filter (min/mean/max) | insns / main π | insns / control step (min/mean/max) | worst-case MACs / step | insns/MAC | stack B |");
    let mut cases: Vec<(String, Vec<u8>, u32, Option<u8>)> = Vec::new();
    for (hidden, certify, count) in [
        (64u16, Certify::Mixed, 40u32),
        (64, Certify::AllUnsafe, 10),
        (256, Certify::Mixed, 10),
        (256, Certify::AllUnsafe, 4),
    ] {
        let s = Synthetic {
            hidden,
            certify,
            ..Synthetic::new(TaskId::CartpoleMove)
        };
        let all_unsafe = (certify == Certify::AllUnsafe).then_some(s.line_search_n + 1);
        cases.push((
            format!("h{hidden}-{certify:?}"),
            synthetic::bundle(&s),
            count,
            all_unsafe,
        ));
    }
    // Every shipped bundle of every task (f32 and int8), as `firmware-sim` would flash it.
    for id in TaskId::ALL {
        for name in [
            format!("weights/{}.bin", id.name()),
            format!("weights/{}-int8.bin", id.name()),
        ] {
            if let Ok(bytes) = std::fs::read(workspace().join(&name)) {
                cases.push((name, bytes, 20, None));
            }
        }
    }
    // Bisection copies (format v3): the device's bisection decides bit for bit as the host's,
    // and the all-unsafe worst case evaluates 2 + ⌈log₂ N⌉ certificates.
    let bisection = |b: &[u8]| {
        bundle_build::with_line_search(b, shield_core::LineSearchRule::Bisection).unwrap()
    };
    let unsafe64 = Synthetic {
        hidden: 64,
        certify: Certify::AllUnsafe,
        ..Synthetic::new(TaskId::CartpoleMove)
    };
    let worst = shield_core::bisection::worst_candidates(unsafe64.line_search_n);
    cases.push((
        "h64-AllUnsafe-bisection".into(),
        bisection(&synthetic::bundle(&unsafe64)),
        10,
        Some(worst),
    ));
    // Word-aligned f32 weights (VLDMIA loops): the worst case at hidden 256 and a shipped bundle.
    let unsafe256 = Synthetic {
        hidden: 256,
        certify: Certify::AllUnsafe,
        ..Synthetic::new(TaskId::CartpoleMove)
    };
    let aligned = |b: &[u8]| bundle_build::with_aligned_f32_weights(b).unwrap();
    cases.push((
        "h256-AllUnsafe-aligned".into(),
        aligned(&synthetic::bundle(&unsafe256)),
        4,
        Some(unsafe256.line_search_n + 1),
    ));
    let cartpole = std::fs::read(workspace().join("weights/cartpole-move.bin")).unwrap();
    cases.push((
        "weights/cartpole-move.bin (aligned)".into(),
        aligned(&cartpole),
        20,
        None,
    ));
    for name in [
        "weights/golden-v1.bin",
        "weights/cartpole-move.bin",
        "weights/cartpole-move-int8.bin",
    ] {
        let bytes = std::fs::read(workspace().join(name)).unwrap();
        cases.push((format!("{name} (bisection)"), bisection(&bytes), 20, None));
    }
    for (name, bytes, count, all_unsafe) in cases {
        let job = Job {
            count,
            with_main: true,
            seed: 42,
            explicit: false,
        };
        let (host, f) =
            m4::bench(&elf, &name, &bytes, &job, &[], true).unwrap_or_else(|e| panic!("{e:#}"));
        assert!(
            f.calibrated,
            "{name}: SysTick does not count 40 instructions per tick under -icount shift=0"
        );
        assert_eq!(
            f.boot,
            ("a".to_string(), "refused".to_string()),
            "{name}: the corrupted newer slot b booted"
        );
        if let Some(n) = all_unsafe {
            // Nothing passes: every input scans all N + 1 candidates (bisection: its bound), the
            // worst case.
            assert!(host
                .iter()
                .all(|h| h.decision.as_ref().unwrap().candidates == n));
        }
        let s = |x: Spread| format!("{} / {:.0} / {}", x.min, x.mean, x.max);
        say(&format!(
            "| {name} | {} | {} | {} | {:.0} | {} | {} | {:.2} | {} |",
            f.z_beta_macs,
            s(f.z_beta),
            s(f.filter),
            f.main.mean,
            s(f.step),
            f.worst_macs,
            f.step.max as f64 / f.worst_macs as f64,
            f.stack
        ));
    }
}

#[test]
fn cortex_m4_replays_a_sil_run_bit_for_bit() {
    use firmware_sim::controllers::ControllerKind;
    use firmware_sim::sil::{self, RunOutcome, SilConfig};
    use firmware_sim::telemetry::Telemetry;

    let Some(elf) = elf() else { return };
    let bytes = synthetic::bundle(&Synthetic::new(TaskId::CartpoleMove));
    let mut flash = firmware_sim::flash::Flash::erased(1 << 17).unwrap();
    flash
        .write_image(
            shield_firmware::boot::Slot::A,
            &bytes,
            PayloadKind::Bundle,
            1,
        )
        .unwrap();
    let cfg = SilConfig {
        task: TaskId::CartpoleMove,
        episodes: 1,
        controller: ControllerKind::Aggressive,
        shield: true,
        faults: "nan@3..5".parse().unwrap(),
        seed: 0,
        max_steps: Some(40),
        record: true,
        unusable: shield_firmware::control::Unusable::SafeDefault,
    };
    let RunOutcome::Ran(r) = sil::run(
        &flash,
        &cfg,
        None::<&mut Telemetry<Vec<u8>>>,
        &mut |_, _| {},
    )
    .unwrap() else {
        panic!("safe-stop")
    };
    let frames = &r.episodes[0].frames;
    let mut inputs = Vec::new();
    for (obs, proposed) in frames {
        for v in obs.iter().chain(proposed) {
            inputs.extend_from_slice(&v.to_le_bytes());
        }
    }
    let job = Job {
        count: frames.len() as u32,
        with_main: false,
        seed: 0,
        explicit: true,
    };
    let (host, f) = m4::bench(&elf, "sil-replay", &bytes, &job, &inputs, false)
        .unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(host.len(), frames.len());
    // The NaN frames are replayed too and answered with the safe default on both sides (the
    // replay re-stamps frames at 60 Hz, so timing faults such as dropouts are not reproduced).
    assert!(host
        .iter()
        .any(|h| h.step_source == shield_firmware::control::ActionSource::FailSafeDefault));
    say(&format!(
        "cortex-m4 SIL replay: {} steps bit-identical; instructions / control step min {} / mean {:.0} / max {}",
        host.len(),
        f.step.min,
        f.step.mean,
        f.step.max
    ));
}

/// The layer bench (`firmware-sim m4 --layers`): every layer of int8 and f32 bundles through
/// the device's dense-layer kernels alone, for one and two candidates, outputs bit-identical to
/// the host's; prints the instructions per multiply-accumulate of each hidden layer.
#[test]
fn cortex_m4_layer_kernels_are_bit_identical_and_counted() {
    let Some(elf) = elf() else { return };
    let mut cases: Vec<(String, Vec<u8>)> = Vec::new();
    for name in [
        "weights/golden-v1.bin",
        "weights/golden-v1-f32.bin",
        "weights/golden-v1-ties-single.bin",
    ] {
        cases.push((name.into(), std::fs::read(workspace().join(name)).unwrap()));
    }
    for hidden in [64u16, 256] {
        let s = Synthetic {
            hidden,
            ..Synthetic::new(TaskId::CartpoleMove)
        };
        let bytes = synthetic::bundle(&s);
        let aligned = bundle_build::with_aligned_f32_weights(&bytes).unwrap();
        cases.push((format!("h{hidden} f32"), bytes));
        // Word-aligned weights take the VLDMIA loops.
        cases.push((format!("h{hidden} f32 aligned"), aligned));
    }
    let f32_golden = std::fs::read(workspace().join("weights/golden-v1-f32.bin")).unwrap();
    cases.push((
        "golden-v1-f32.bin aligned".into(),
        bundle_build::with_aligned_f32_weights(&f32_golden).unwrap(),
    ));
    for (name, bytes) in cases {
        let recs = firmware_sim::m4_layers::layer_bench(&elf, &name, &bytes, 7)
            .unwrap_or_else(|e| panic!("{e:#}"));
        let b = shield_core::Bundle::parse(&bytes).unwrap();
        let layers: usize = [
            &b.parts().drc.trunk,
            &b.parts().drc.mu,
            &b.parts().drc.log_sigma,
            &b.parts().shield,
        ]
        .iter()
        .map(|n| n.layers.len())
        .sum::<usize>()
            + b.parts().main.as_ref().map_or(0, |m| m.layers.len());
        assert_eq!(
            recs.len(),
            2 * layers,
            "{name}: one record per layer and block size"
        );
        for r in recs.iter().filter(|r| r.n_in >= 16 && r.n_out >= 16) {
            say(&format!(
                "cortex-m4 layer kernels, {name}: net {} layer {} {}×{} × {} candidates: {} instructions, {:.2} per MAC",
                r.net, r.layer, r.n_out, r.n_in, r.lanes, r.insns,
                r.insns as f64 / r.macs() as f64
            ));
        }
    }
}

/// The synthetic hidden-64 Cartpole-Move bundle (f32) the extremes tests rewrite.
fn hidden64_f32() -> Vec<u8> {
    synthetic::bundle(&Synthetic {
        hidden: 64,
        ..Synthetic::new(TaskId::CartpoleMove)
    })
}

/// Every network's layers, in the layer bench's order (trunk, μ, log σ, shield, main).
fn nets_mut<'p, 'a>(
    p: &'p mut shield_core::BundleParts<'a>,
) -> Vec<&'p mut [shield_core::Layer<'a>]> {
    let mut nets: Vec<&mut [shield_core::Layer<'a>]> = vec![
        &mut p.drc.trunk.layers[..],
        &mut p.drc.mu.layers[..],
        &mut p.drc.log_sigma.layers[..],
        &mut p.shield.layers[..],
    ];
    if let Some(m) = &mut p.main {
        nets.push(&mut m.layers[..]);
    }
    nets
}

/// The fused int8 layer (`shield_kernels::i8_layer_double`, `SMLAD` sums and the double-rounding
/// requantization in core registers) on the device, against the host at the rule's extremes:
/// the requantizing layers of a quantized hidden-64 bundle rewritten so that their channels
/// take every shift in `[-31, 30]`, multipliers `0`, `1`, `2³⁰`, `i32::MAX` and random ones,
/// weights of ±127 and biases at the accumulator bound's edge (`n·127·255 + |bias| < 2³¹`),
/// with and without ReLU; the layer bench runs each layer for one and two candidates and checks
/// every output bit against the host's (whose kernels `shield-core/tests/kernels.rs` checks
/// against the scalar rule).
#[test]
fn cortex_m4_fused_int8_layer_equals_the_host_at_the_extremes() {
    use rand::{Rng, SeedableRng};
    use shield_core::{I8Output, Tensors};
    let Some(elf) = elf() else { return };
    let q = host_trainer::quantize::quantize_bundle(&hidden64_f32(), &Default::default()).unwrap();
    let b = shield_core::Bundle::parse(&q.bytes).unwrap();
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    // Owned tensors of every requantizing layer, built before the parts borrow them.
    struct Owned {
        w: Vec<u8>,
        b: Vec<u8>,
        q: Vec<u8>,
        shift: Vec<u8>,
    }
    let mut owned = Vec::new();
    let p = b.parts();
    let mut shapes = p.clone();
    for (ni, layers) in nets_mut(&mut shapes).into_iter().enumerate() {
        for (li, l) in layers.iter().enumerate() {
            let (n_in, n_out) = (usize::from(l.n_in), usize::from(l.n_out));
            let extreme_w = (ni + li) % 2 == 0;
            let w: Vec<u8> = (0..n_in * n_out)
                .map(|i| {
                    if extreme_w {
                        if (i / n_in) % 3 == 0 {
                            -127i8
                        } else {
                            127
                        }
                    } else {
                        r.random_range(-127i8..=127)
                    }
                })
                .map(|v| v as u8)
                .collect();
            let limit = i32::MAX - (n_in as i32) * 127 * 255 - 1;
            let bias: Vec<u8> = (0..n_out)
                .flat_map(|c| {
                    match c % 4 {
                        0 => limit,
                        1 => -limit,
                        _ => r.random_range(-limit..=limit),
                    }
                    .to_le_bytes()
                })
                .collect();
            let mult: Vec<u8> = (0..n_out)
                .flat_map(|c| {
                    match c % 6 {
                        0 => i32::MAX,
                        1 => 1 << 30,
                        2 => 0,
                        3 => 1,
                        _ => r.random_range(0..=i32::MAX),
                    }
                    .to_le_bytes()
                })
                .collect();
            let shift: Vec<u8> = (0..n_out)
                .map(|c| ((c + 7 * li) % 62) as i8 - 31)
                .map(|v| v as u8)
                .collect();
            owned.push(Owned {
                w,
                b: bias,
                q: mult,
                shift,
            });
        }
    }
    let mut parts = p.clone();
    let mut k = 0;
    let mut rewritten = 0;
    fn fix<'a>(
        layers: &mut [shield_core::Layer<'a>],
        owned: &'a [Owned],
        k: &mut usize,
        rewritten: &mut usize,
    ) {
        for l in layers.iter_mut() {
            let o = &owned[*k];
            *k += 1;
            if let Tensors::I8 {
                weights,
                bias,
                output:
                    I8Output::Requant {
                        multiplier, shift, ..
                    },
                ..
            } = &mut l.tensors
            {
                *weights = &o.w;
                *bias = &o.b;
                *multiplier = &o.q;
                *shift = &o.shift;
                // ReLU on every other requantizing layer (lower bound out_zero or −128).
                l.relu = *rewritten & 1 == 0;
                *rewritten += 1;
            }
        }
    }
    for layers in nets_mut(&mut parts) {
        fix(layers, &owned, &mut k, &mut rewritten);
    }
    assert!(rewritten >= 5, "every network has a requantizing layer");
    let bytes = bundle_build::write_parts(&parts).expect("the extreme layers still parse");
    let recs = firmware_sim::m4_layers::layer_bench(&elf, "fused-extremes", &bytes, 11)
        .unwrap_or_else(|e| panic!("{e:#}"));
    assert!(recs.iter().any(|r| r.n_out == 64 && r.n_in == 64));
    say(&format!(
        "cortex-m4 fused int8 layer at the extremes: {} layer runs bit-identical to the host",
        recs.len()
    ));
}

/// The whole-layer f32 kernel (`shield_kernels::f32_layer`: start values, `VMLA.F32` sums,
/// ReLU and stores in one block per four channels) on the device, against the host at the
/// extremes: every f32 layer of a hidden-64 bundle rewritten with weights and biases of every
/// kind the sums can meet without an overflow (magnitudes up to 10³⁶, denormals, `±0.0`, rows of
/// `−0.0` weights on a `−0.0` bias, whose sums are `±0.0` by the inputs' signs), ReLU on every
/// other layer; each layer then runs for one and two candidates from word-aligned weights (the
/// `VLDMIA` loops) and from the unaligned original (`LDR` + `VMOV`), with widths that leave
/// remainder inputs (5, 4) and remainder channels (1), and every output bit is compared with
/// the host's.
#[test]
fn cortex_m4_f32_layer_equals_the_host_at_the_extremes() {
    use rand::{Rng, SeedableRng};
    use shield_core::Tensors;
    let Some(elf) = elf() else { return };
    let f32_bytes = hidden64_f32();
    let b = shield_core::Bundle::parse(&f32_bytes).unwrap();
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let value = |r: &mut rand_chacha::ChaCha8Rng, k: usize| -> f32 {
        match k % 8 {
            0 => r.random_range(-1e36f32..1e36),
            1 => r.random_range(-1e-38f32..1e-38), // denormal products with |x| < 1
            2 => -0.0,
            3 => 0.0,
            4 => f32::from_bits(r.random_range(1u32..0x0080_0000)), // a denormal
            _ => r.random_range(-2.0f32..2.0),
        }
    };
    let p = b.parts();
    let mut shapes = p.clone();
    let mut owned: Vec<(Vec<u8>, Vec<u8>)> = Vec::new();
    for layers in nets_mut(&mut shapes) {
        for l in layers.iter() {
            let (n_in, n_out) = (usize::from(l.n_in), usize::from(l.n_out));
            let mut w = Vec::with_capacity(4 * n_in * n_out);
            let mut bias = Vec::with_capacity(4 * n_out);
            for c in 0..n_out {
                let kind = r.random_range(0..8usize);
                for _ in 0..n_in {
                    let v = if c % 5 == 2 {
                        -0.0
                    } else {
                        let k = if r.random_bool(0.5) { kind } else { 7 };
                        value(&mut r, k)
                    };
                    w.extend_from_slice(&v.to_le_bytes());
                }
                let bv = if c % 5 == 2 { -0.0 } else { value(&mut r, c) };
                bias.extend_from_slice(&bv.to_le_bytes());
            }
            owned.push((w, bias));
        }
    }
    let mut parts = p.clone();
    let mut k = 0;
    fn fix<'a>(
        layers: &mut [shield_core::Layer<'a>],
        owned: &'a [(Vec<u8>, Vec<u8>)],
        k: &mut usize,
    ) {
        for l in layers.iter_mut() {
            let (w, b) = &owned[*k];
            if let Tensors::F32 { weights, bias } = &mut l.tensors {
                *weights = w;
                *bias = b;
            }
            // ReLU on every other layer.
            l.relu = (*k).is_multiple_of(2);
            *k += 1;
        }
    }
    for layers in nets_mut(&mut parts) {
        fix(layers, &owned, &mut k);
    }
    let bytes = bundle_build::write_parts(&parts).expect("the extreme layers still parse");
    let aligned = bundle_build::with_aligned_f32_weights(&bytes).unwrap();
    for (name, bundle) in [("f32-extremes", &bytes), ("f32-extremes aligned", &aligned)] {
        let recs = firmware_sim::m4_layers::layer_bench(&elf, name, bundle, 19)
            .unwrap_or_else(|e| panic!("{e:#}"));
        assert!(recs.iter().any(|r| r.n_out == 64 && r.n_in == 64));
        assert!(recs.iter().any(|r| r.n_out == 1), "a remainder channel");
        say(&format!(
            "cortex-m4 f32 layer at the extremes ({name}): {} layer runs bit-identical to the host",
            recs.len()
        ));
    }
}
