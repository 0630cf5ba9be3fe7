//! DRPO trainer (work in progress, see issue 4).
