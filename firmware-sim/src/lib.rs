//! Firmware simulator (work in progress, see issue 5).
