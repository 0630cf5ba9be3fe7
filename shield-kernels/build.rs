//! Selects the Cortex-M4 kernels by target name: ARM's DSP and FPU target features are not
//! stable `cfg`s, so `thumbv7em` (DSP extension: SMLAD, SXTB16) and `eabihf` (single-precision
//! FPU: VMLA) are read off the target triple.

fn main() {
    println!("cargo:rustc-check-cfg=cfg(m4_dsp)");
    println!("cargo:rustc-check-cfg=cfg(m4_fpu)");
    println!("cargo:rerun-if-changed=build.rs");
    let target = std::env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv7em") {
        println!("cargo:rustc-cfg=m4_dsp");
        if target.ends_with("eabihf") {
            println!("cargo:rustc-cfg=m4_fpu");
        }
    }
}
