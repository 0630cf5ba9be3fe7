//! Gaussian dynamics-model ensemble (see `shared/reference/drpo.md`, "Model"). Work in progress.
