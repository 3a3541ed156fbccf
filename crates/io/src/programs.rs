//! External programs the tool runs (ffmpeg, ffprobe, unifusion-rerun), found on PATH so that a
//! missing one is reported by name before any work starts.

use std::path::PathBuf;

/// The first file named `name` (plus the platform's executable suffix) in a PATH directory.
pub fn on_path(name: &str) -> Option<PathBuf> {
    let file = format!("{name}{}", std::env::consts::EXE_SUFFIX);
    std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()).map(|d| d.join(&file)).find(|p| p.is_file())
}
