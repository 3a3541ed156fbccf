//! `unifusion check`: load and validate a scene directory, print a summary.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Scene directory.
    #[arg(long)]
    scene: PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    let s = uf_io::Scene::open(&a.scene)?;
    let (e, _) = uf_geom::scene_extent(&s.cameras);
    println!(
        "{}: ok, {} cameras ({} train), {} frames at {} fps, mono {:?}{}, extent {:.3}",
        a.scene.display(),
        s.cameras.len(),
        s.train_indices().len(),
        s.frames(),
        s.json.fps,
        s.mono_kind(),
        if s.has_mono() { "" } else { " (absent)" },
        e
    );
    Ok(())
}
