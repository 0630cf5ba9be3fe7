//! DRPO safety shield runtime (work in progress, see issue 2).
#![no_std]
#![forbid(unsafe_code)]
