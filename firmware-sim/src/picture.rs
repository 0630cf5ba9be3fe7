//! `episode.png`: one episode with and without the shield, drawn by the tasks crate's renderer.

use std::path::Path;

use tasks::{TaskId, Trajectory};

/// Draw labelled episodes of `task` into a PNG at `path`.
///
/// # Errors
/// The renderer's error, naming the path.
pub fn render(task: TaskId, episodes: &[(&str, &Trajectory)], path: &Path) -> anyhow::Result<()> {
    tasks::render_episodes(task, episodes, path)
        .map_err(|e| anyhow::anyhow!("{}: cannot draw the episodes: {e}", path.display()))
}
