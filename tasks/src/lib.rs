//! The four DRPO plants (work in progress, see issue 3).
