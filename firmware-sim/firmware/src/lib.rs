//! Firmware logic of the DRPO shield controller: the same code runs in the host simulator
//! (`firmware-sim`) and on the Cortex-M4 (`firmware-sim/cortex-m4`).
//!
//! - [`image`]: the 32-byte image header (magic, version, length, CRC) around a payload in flash.
//! - [`boot`]: pick the newest valid of two slots, refuse a bad one with its reason, safe-stop if none;
//! - [`control`]: the lock-step control step (sensor frame → main action → shield filter → command)
//!   with fault detection and fail-safe actions;
//! - [`board`]: the Cortex-M4 memory map (where the slots and the job image live);
//! - [`bench`]: deterministic bench jobs (inputs → `z_beta` / `filter`) shared with the Cortex-M4 build;
//!   [`layer_bench`]: the dense-layer kernels alone, layer by layer.
//!
//! `no_std`, no alloc, no `unsafe`; every failure is a typed `Copy` error, never a panic.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod bench;
pub mod board;
pub mod boot;
pub mod control;
pub mod image;
pub mod layer_bench;
