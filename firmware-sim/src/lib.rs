//! Firmware simulator: flash a shield bundle into a simulated controller, boot it, and run it in
//! the loop against the tasks' plants (software-in-the-loop), with fault injection.
//!
//! - [`flash`]: the simulated flash device, its two image slots and flashing a bundle;
//!   [`files`]: reading and writing files, the workspace root;
//! - [`sil`]: the harness (clock, sensors, actuators, plant, faults) around the firmware, and
//!   what boots from a flash (its bundle, its task);
//! - [`faults`]: the `--faults` spec and fault models; [`controllers`]: the built-in controllers;
//! - [`cost`]: MACs per step against the 168 MHz budget; [`telemetry`]: the per-step CSV;
//! - [`m4`]: the host side of the Cortex-M4 build (images and jobs for QEMU, records, sizes,
//!   reports); [`m4_layers`]: the dense-layer kernels alone on the Cortex-M4;
//! - [`margin`]: the bundle with a deployment safety margin δ; [`line_search`]: the scan and
//!   bisection rules compared on recorded frames;
//! - [`certify`]: the check before flashing (a campaign of controllers, δ calibrated on one half
//!   of the episodes and checked on the other), [`certify_report`] what it writes;
//!   [`attacks`]: its parametric attack families;
//! - [`circling`]: the second navigation attack (orbits through the hazard field);
//! - [`external`]: your own controller as a process (line protocol), [`actions`]: open-loop
//!   actions from a file;
//! - [`demo`]: the main command (every task's shipped bundle against its attacking controllers),
//!   [`panels`] its pictures;
//! - [`report`], [`inspect`], [`picture`]: what the user sees; [`cli`], [`cli_certify`]: the
//!   command line (arguments, calls into the modules above, exit codes).
//!
//! The firmware logic itself (image header, boot, control step, fail-safe) is the `no_std` crate
//! `shield-firmware` (`firmware-sim/firmware`), shared with the Cortex-M4 build.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod actions;
pub mod attacks;
pub mod certify;
pub mod certify_faults;
pub mod certify_faults_report;
pub mod certify_report;
pub mod circling;
pub mod cli;
pub mod cli_certify;
pub mod cli_plausibility;
pub mod controllers;
pub mod cost;
pub mod demo;
pub mod external;
pub mod faults;
pub mod files;
pub mod flash;
pub mod inspect;
pub mod line_search;
pub mod m4;
pub mod m4_layers;
pub mod margin;
pub mod panels;
pub mod picture;
pub mod plausibility;
pub mod predictor_fit;
pub mod report;
pub mod sil;
pub mod synthetic;
pub mod telemetry;
