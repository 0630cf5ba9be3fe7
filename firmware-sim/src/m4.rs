//! Host side of the Cortex-M4 build: make the images QEMU loads, run the firmware under
//! `qemu-system-arm -machine mps2-an386 -icount shift=0`, parse its semihosting records, compare
//! them bit for bit with the host, and read section sizes from the ELF.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use shield_firmware::bench::Record;
use shield_firmware::board::{JOB_ADDR, SLOTS_ADDR, SLOT_LEN};
use shield_firmware::image::{ImageHeader, PayloadKind};

use crate::flash::Flash;

/// The firmware crate's manifest, relative to the workspace root.
pub const MANIFEST: &str = "firmware-sim/cortex-m4/Cargo.toml";
/// The cross target.
pub const TARGET: &str = "thumbv7em-none-eabihf";

/// A bare image (header + payload) for the job region.
pub fn job_image(kind: PayloadKind, payload: &[u8]) -> Vec<u8> {
    let mut v = ImageHeader::for_payload(payload, kind, 1).encode().to_vec();
    v.extend_from_slice(payload);
    v
}

/// A two-slot flash image of the board's slot size, the firmware's view at `SLOTS_ADDR`.
pub fn slots_flash() -> Flash {
    // SLOT_LEN is a whole number of sectors by construction (checked in the tests).
    Flash::erased(SLOT_LEN).unwrap_or_else(|_| unreachable!("board slot length is sector-aligned"))
}

/// Why the cross build or QEMU cannot run here (then the caller skips), or `None` if both can.
pub fn missing_tools() -> Option<String> {
    let qemu = Command::new("qemu-system-arm")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    if !matches!(qemu, Ok(s) if s.success()) {
        return Some(
            "qemu-system-arm is not installed (Debian: apt-get install qemu-system-arm)".into(),
        );
    }
    let sysroot = Command::new("rustc").args(["--print", "sysroot"]).output();
    let Ok(out) = sysroot else {
        return Some("rustc not found".into());
    };
    let root = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    if !root.join("lib/rustlib").join(TARGET).exists() {
        return Some(format!(
            "the {TARGET} target is not installed (rustup target add {TARGET})"
        ));
    }
    None
}

/// Build the firmware (`cargo build --release --target thumbv7em-none-eabihf`) with its own
/// target directory under `target/`; returns the ELF path.
///
/// # Errors
/// The build failed: the error carries cargo's stderr (a panic-never link error shows there).
pub fn build(workspace: &Path, features: &[&str]) -> anyhow::Result<PathBuf> {
    let target_dir = workspace.join("target").join("cortex-m4");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace)
        .args([
            "build",
            "--release",
            "--target",
            TARGET,
            "--manifest-path",
            MANIFEST,
        ])
        .arg("--target-dir")
        .arg(&target_dir);
    if !features.is_empty() {
        cmd.args(["--features", &features.join(",")]);
    }
    // Host-only flags of an outer build must not leak into the cross build.
    cmd.env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS");
    let out = cmd
        .output()
        .context("running cargo for the Cortex-M4 build")?;
    if !out.status.success() {
        bail!("{}", String::from_utf8_lossy(&out.stderr));
    }
    Ok(target_dir
        .join(TARGET)
        .join("release")
        .join("shield-firmware-m4"))
}

/// Run the firmware under QEMU with the slots and job images loaded; returns its stdout.
///
/// # Errors
/// QEMU could not start, timed out, or printed no `DONE` record.
pub fn run_qemu(elf: &Path, slots: &Path, job: &Path, timeout: Duration) -> anyhow::Result<String> {
    let mut child = Command::new("qemu-system-arm")
        .args(["-cpu", "cortex-m4", "-machine", "mps2-an386", "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", "shift=0"])
        .arg("-device")
        .arg(format!(
            "loader,file={},addr={SLOTS_ADDR:#x}",
            slots.display()
        ))
        .arg("-device")
        .arg(format!("loader,file={},addr={JOB_ADDR:#x}", job.display()))
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting qemu-system-arm")?;
    // Drain stdout and stderr while QEMU runs: a full pipe would block its semihosting writes.
    let drain = |r: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut buf = String::new();
            if let Some(mut r) = r {
                let _ = r.read_to_string(&mut buf);
            }
            buf
        })
    };
    let out_reader = drain(
        child
            .stdout
            .take()
            .map(|o| Box::new(o) as Box<dyn std::io::Read + Send>),
    );
    let err_reader = drain(
        child
            .stderr
            .take()
            .map(|e| Box::new(e) as Box<dyn std::io::Read + Send>),
    );
    let start = Instant::now();
    loop {
        if child.try_wait()?.is_some() {
            break;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            bail!("QEMU did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let text = out_reader.join().unwrap_or_default();
    let stderr = err_reader.join().unwrap_or_default();
    if !text.lines().any(|l| l.starts_with("DONE")) {
        bail!("no DONE record from the firmware; stdout:\n{text}\nstderr:\n{stderr}");
    }
    Ok(text)
}

/// One semihosting record: its tag and `key=value` fields.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct M4Record {
    /// `CAL`, `BOOT`, `REC`, `GOLD`, ...
    pub tag: String,
    /// Fields.
    pub fields: HashMap<String, String>,
}

impl M4Record {
    /// Field `key` as text ("" if absent).
    pub fn get(&self, key: &str) -> &str {
        self.fields.get(key).map_or("", String::as_str)
    }

    /// Field `key` as a number (0 if absent or malformed).
    pub fn num(&self, key: &str) -> u64 {
        self.get(key).parse().unwrap_or(0)
    }
}

/// Parse the firmware's output into records.
pub fn parse(stdout: &str) -> Vec<M4Record> {
    stdout
        .lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            let tag = it.next()?.to_string();
            let fields = it
                .filter_map(|kv| kv.split_once('='))
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect();
            Some(M4Record { tag, fields })
        })
        .collect()
}

fn hex(bits: u32) -> String {
    format!("{bits:08x}")
}

/// The host's rendering of a bench record in the firmware's `REC` format (decision fields only).
pub fn expected_fields(r: &Record, act_dim: usize) -> Vec<(&'static str, String)> {
    let mut v = vec![("i", r.index.to_string())];
    v.push((
        "z",
        r.z_beta.map_or("err".to_string(), |z| hex(z.to_bits())),
    ));
    match &r.decision {
        Ok(d) => {
            let act: Vec<String> = d.action().iter().map(|a| hex(a.to_bits())).collect();
            v.push(("act", act.join(",")));
            v.push(("k", hex(d.k.to_bits())));
            v.push(("zd", hex(d.z_beta.to_bits())));
            v.push(("int", u8::from(d.intervened).to_string()));
            v.push(("cand", d.candidates.to_string()));
        }
        Err(_) => v.push(("act", "err".to_string())),
    }
    let sa: Vec<String> = r
        .step_action
        .iter()
        .take(act_dim)
        .map(|a| hex(a.to_bits()))
        .collect();
    v.push(("sa", sa.join(",")));
    v.push(("src", r.step_source.name().to_string()));
    v
}

/// Compare the host's bench records with the firmware's `REC` records, field by field.
///
/// # Errors
/// The first difference, naming the record and field.
pub fn compare_bench(host: &[Record], act_dim: usize, m4: &[M4Record]) -> anyhow::Result<()> {
    let recs: Vec<&M4Record> = m4.iter().filter(|r| r.tag == "REC").collect();
    if recs.len() != host.len() {
        bail!(
            "the firmware printed {} records, the host computed {}",
            recs.len(),
            host.len()
        );
    }
    for (h, m) in host.iter().zip(recs) {
        for (k, v) in expected_fields(h, act_dim) {
            if m.get(k) != v {
                bail!(
                    "record {}: {k} differs: host {v}, Cortex-M4 {}",
                    h.index,
                    m.get(k)
                );
            }
        }
    }
    Ok(())
}

/// Min / mean / max of a list of counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    /// Smallest.
    pub min: u64,
    /// Mean.
    pub mean: f64,
    /// Largest.
    pub max: u64,
}

impl Spread {
    /// Of `values` (zeros if empty).
    pub fn of(values: impl IntoIterator<Item = u64>) -> Spread {
        let v: Vec<u64> = values.into_iter().collect();
        if v.is_empty() {
            return Spread {
                min: 0,
                mean: 0.0,
                max: 0,
            };
        }
        Spread {
            min: v.iter().copied().min().unwrap_or(0),
            mean: v.iter().sum::<u64>() as f64 / v.len() as f64,
            max: v.iter().copied().max().unwrap_or(0),
        }
    }
}

/// Section sizes of the firmware ELF.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sizes {
    /// `.vector_table` + `.text`.
    pub text: u64,
    /// `.rodata`.
    pub rodata: u64,
    /// `.data` (in flash and RAM).
    pub data: u64,
    /// `.bss` + `.uninit`.
    pub bss: u64,
}

/// Read section sizes with `arm-none-eabi-size -A`, or `readelf -S` where that is missing.
///
/// # Errors
/// Neither tool ran.
pub fn sizes(elf: &Path) -> anyhow::Result<Sizes> {
    let mut s = Sizes::default();
    let mut add = |name: &str, size: u64| match name {
        ".vector_table" | ".text" => s.text += size,
        ".rodata" => s.rodata += size,
        ".data" => s.data += size,
        ".bss" | ".uninit" => s.bss += size,
        _ => {}
    };
    if let Ok(out) = Command::new("arm-none-eabi-size")
        .arg("-A")
        .arg(elf)
        .output()
    {
        if out.status.success() {
            for line in String::from_utf8_lossy(&out.stdout).lines() {
                let f: Vec<&str> = line.split_whitespace().collect();
                if let [name, size, _addr] = f[..] {
                    if let Ok(n) = size.parse() {
                        add(name, n);
                    }
                }
            }
            return Ok(s);
        }
    }
    let out = Command::new("readelf")
        .args(["-S", "-W"])
        .arg(elf)
        .output()
        .context("neither arm-none-eabi-size nor readelf could run")?;
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        // "  [ 2] .text  PROGBITS  00000400 000400 0010cc 00  AX  0   0  4"
        let f: Vec<&str> = line
            .split(']')
            .nth(1)
            .unwrap_or("")
            .split_whitespace()
            .collect();
        if f.len() > 4 {
            if let Ok(n) = u64::from_str_radix(f[4], 16) {
                add(f[0], n);
            }
        }
    }
    Ok(s)
}

/// Figures of one bench job on the Cortex-M4.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchFigures {
    /// MACs of one `z_beta` from scratch.
    pub z_beta_macs: u64,
    /// Worst-case MACs of a control step (full line search and π).
    pub worst_macs: u64,
    /// Instructions per `z_beta`.
    pub z_beta: Spread,
    /// Instructions per `filter(Eval)`.
    pub filter: Spread,
    /// Instructions per main-policy pass.
    pub main: Spread,
    /// Instructions per whole `Firmware::step`.
    pub step: Spread,
    /// Stack high-water mark in bytes.
    pub stack: u64,
    /// The `CAL` record read 2n instructions within one tick.
    pub calibrated: bool,
    /// Which slot booted and the other's status (`a`/`b`, `valid`/`refused`).
    pub boot: (String, String),
}

/// Write `bundle` into slot a of a board-sized two-slot image at `path`; with `corrupt_b`, also a
/// newer copy with one flipped bit into slot b (the device must refuse it and boot a).
///
/// # Errors
/// Flash or I/O errors.
pub fn write_slots(path: &Path, bundle: &[u8], corrupt_b: bool) -> anyhow::Result<()> {
    use shield_firmware::boot::Slot;
    let mut flash = slots_flash();
    flash.write_image(Slot::A, bundle, PayloadKind::Bundle, 1)?;
    if corrupt_b {
        flash.write_image(Slot::B, bundle, PayloadKind::Bundle, 2)?;
        let b = flash.slot_range(Slot::B).start;
        flash.bytes_mut()[b + 100] ^= 0x10;
    }
    std::fs::write(path, flash.bytes()).with_context(|| format!("{}", path.display()))
}

/// A file in the temp directory for a job called `name`. Names are labels chosen by callers
/// (a bundle's path, say), so anything but ASCII letters, digits, `.` and `-` becomes `_`: the
/// result is always one file name, never a path into a directory that does not exist.
fn tmp_path(name: &str) -> PathBuf {
    let file: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    std::env::temp_dir().join(format!("firmware-sim-m4-{}-{file}", std::process::id()))
}

/// Run `job` image `kind`/`payload` on the firmware with `bundle` in slot a; returns the records.
///
/// # Errors
/// QEMU failures, or a firmware that reports failure (`DONE ok=0`).
pub fn run_job(
    elf: &Path,
    name: &str,
    bundle: &[u8],
    corrupt_b: bool,
    kind: PayloadKind,
    payload: &[u8],
) -> anyhow::Result<Vec<M4Record>> {
    let slots = tmp_path(&format!("{name}-slots.img"));
    let job = tmp_path(&format!("{name}-job.img"));
    write_slots(&slots, bundle, corrupt_b)?;
    std::fs::write(&job, job_image(kind, payload))?;
    let out = run_qemu(elf, &slots, &job, Duration::from_secs(600));
    let _ = std::fs::remove_file(&slots);
    let _ = std::fs::remove_file(&job);
    let recs = parse(&out?);
    let done = recs.iter().find(|r| r.tag == "DONE");
    if done.map(|d| d.get("ok")) != Some("1") {
        bail!("{name}: the firmware reported failure: {recs:?}");
    }
    Ok(recs)
}

/// Run a bench job on the Cortex-M4 and on the host, compare every decision bit, and collect the
/// instruction counts.
///
/// # Errors
/// A bundle that does not parse, QEMU failures, or any differing decision.
pub fn bench(
    elf: &Path,
    name: &str,
    bundle_bytes: &[u8],
    job: &shield_firmware::bench::Job,
    inputs: &[u8],
    corrupt_b: bool,
) -> anyhow::Result<(Vec<Record>, BenchFigures)> {
    let bundle = shield_core::Bundle::parse(bundle_bytes).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut host = Vec::new();
    shield_firmware::bench::run(&bundle, job, inputs, &mut || 0, &mut |r| host.push(*r));
    let mut payload = job.encode().to_vec();
    payload.extend_from_slice(inputs);
    let recs = run_job(
        elf,
        name,
        bundle_bytes,
        corrupt_b,
        PayloadKind::BenchJob,
        &payload,
    )?;
    compare_bench(&host, usize::from(bundle.header().act_dim), &recs)
        .with_context(|| format!("{name}: Cortex-M4 and host differ"))?;
    let tagged = |tag: &str| -> Option<&M4Record> { recs.iter().find(|r| r.tag == tag) };
    let rec: Vec<&M4Record> = recs.iter().filter(|r| r.tag == "REC").collect();
    let spread = |key: &str| Spread::of(rec.iter().map(|r| r.num(key)));
    let calibrated = tagged("CAL").is_some_and(|c| {
        (c.num("ticks") * c.num("insns_per_tick")).abs_diff(c.num("extra_insns"))
            <= c.num("insns_per_tick")
    });
    let boot = tagged("BOOT").map_or((String::new(), String::new()), |b| {
        (b.get("slot").to_string(), b.get("b").to_string())
    });
    let figures = BenchFigures {
        z_beta_macs: u64::from(bundle.macs_per_z_beta()),
        worst_macs: u64::from(bundle.macs_per_eval_worst())
            + bundle
                .parts()
                .main
                .as_ref()
                .map_or(0, crate::cost::network_macs),
        z_beta: spread("insz"),
        filter: spread("insf"),
        main: spread("insm"),
        step: spread("inss"),
        stack: tagged("STACK").map_or(0, |s| s.num("bytes")),
        calibrated,
        boot,
    };
    Ok((host, figures))
}

/// Replay recorded control steps on the Cortex-M4: each `(sensor frame, proposed action)` of
/// `frames` (a SIL run's episode, unusable frames included: the device must answer them as the
/// host did) goes through `Firmware::step` under QEMU with `bundle` booted, every decision is
/// compared bit for bit with the host, and the instructions per control step come back.
/// `with_main`: the bundle's π proposes on the device (the recorded proposals are then ignored).
///
/// # Errors
/// No frame to replay, QEMU failures, or a decision that differs from the host's.
pub fn replay(
    elf: &Path,
    name: &str,
    bundle: &[u8],
    frames: &[(Vec<f32>, Vec<f32>)],
    act_dim: usize,
    with_main: bool,
) -> anyhow::Result<BenchFigures> {
    let mut inputs = Vec::new();
    let mut count = 0u32;
    for (obs, proposed) in frames {
        let p: Vec<f32> = if with_main {
            vec![0.0; act_dim]
        } else {
            proposed.clone()
        };
        for v in obs.iter().chain(&p) {
            inputs.extend_from_slice(&v.to_le_bytes());
        }
        count += 1;
    }
    if count == 0 {
        bail!("no control step to replay");
    }
    let job = shield_firmware::bench::Job {
        count,
        with_main,
        seed: 0,
        explicit: true,
    };
    Ok(bench(elf, name, bundle, &job, &inputs, false)?.1)
}

/// The firmware ELF to measure: the panic-never release build, or, if that link fails, the
/// `find-panics` build of the same code (the second value says which, with the link error).
///
/// # Errors
/// Both builds failed.
pub fn build_for_measuring(workspace: &Path) -> anyhow::Result<(PathBuf, Option<String>)> {
    match build(workspace, &[]) {
        Ok(elf) => Ok((elf, None)),
        Err(e) => {
            let why = format!("{e:#}");
            let elf = build(workspace, &["find-panics"])?;
            Ok((elf, Some(why)))
        }
    }
}

/// The job of `firmware-sim m4`: `count` bench inputs drawn on the device from `seed`, the main
/// policy included.
pub fn bench_job(count: u32, seed: u64) -> shield_firmware::bench::Job {
    shield_firmware::bench::Job {
        count,
        with_main: true,
        seed,
        explicit: false,
    }
}

/// [`bench`] `bundle` with [`bench_job`]`(count, seed)`: the figures of `firmware-sim m4`.
///
/// # Errors
/// As [`bench`].
pub fn bench_bundle(
    elf: &Path,
    name: &str,
    bundle: &[u8],
    count: u32,
    seed: u64,
) -> anyhow::Result<BenchFigures> {
    Ok(bench(elf, name, bundle, &bench_job(count, seed), &[], false)?.1)
}

/// The lines of a link error that name a panic (why the find-panics build is measured instead).
pub fn panic_lines(link_error: &str) -> String {
    link_error
        .lines()
        .filter(|l| l.contains("panic"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The report of `firmware-sim m4`: instructions per part of a control step over `count` inputs,
/// MACs, the target, and the sizes of the image.
pub fn bench_report(count: u32, f: &BenchFigures, sizes: &Sizes) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Cortex-M4 (QEMU mps2-an386, -icount shift=0): {count} inputs, decisions bit-identical to the host"
    );
    s.push_str("| | min | mean | max |\n|---|---|---|---|\n");
    for (name, v) in [
        ("insns / z_beta", f.z_beta),
        ("insns / filter", f.filter),
        ("insns / main policy", f.main),
        ("insns / control step", f.step),
    ] {
        let _ = writeln!(s, "| {name} | {} | {:.0} | {} |", v.min, v.mean, v.max);
    }
    let _ = writeln!(
        s,
        "z_beta MACs {}, worst-case MACs / step {}; target <= {} instructions / step",
        f.z_beta_macs,
        f.worst_macs,
        crate::cost::TARGET_INSNS_PER_STEP
    );
    let _ = writeln!(
        s,
        ".text {} B, .rodata {} B, .data {} B, .bss {} B, stack high-water {} B",
        sizes.text, sizes.rodata, sizes.data, sizes.bss, f.stack
    );
    s
}

/// The first `n` recorded control steps of episode 0 of a SIL run (what a replay sends).
pub fn episode_frames(r: &crate::sil::RunReport, n: usize) -> &[(Vec<f32>, Vec<f32>)] {
    let frames = r.episodes.first().map_or(&[][..], |e| &e.frames[..]);
    &frames[..frames.len().min(n)]
}

/// The line of `firmware-sim run --m4`: `count` steps replayed, their instructions per step.
pub fn replay_line(count: usize, f: &BenchFigures, find_panics: bool) -> String {
    format!(
        "Cortex-M4 (QEMU, measured{}): {count} steps of episode 0 replayed bit-identically; instructions / control step min {} / mean {:.0} / max {} (target <= {})",
        if find_panics { ", find-panics build" } else { "" },
        f.step.min,
        f.step.mean,
        f.step.max,
        crate::cost::TARGET_INSNS_PER_STEP
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn temp_file_names_never_contain_a_separator() {
        let p = super::tmp_path("weights/cartpole-move.bin-slots.img");
        assert_eq!(p.parent(), Some(std::env::temp_dir().as_path()));
        assert!(p
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .ends_with("weights_cartpole-move.bin-slots.img"));
    }
}
