//! `unifusion prepare`: the inputs Stage 1 needs, from images and cameras alone — the
//! monocular prior by Depth Anything V2 (feature `dav2`) and reference geometry by triangulation
//! (or from a PLY / COLMAP model); `uf_pipeline::prepare` does the work.

use anyhow::{bail, Result};
use std::path::PathBuf;
use uf_pipeline::prepare::{MonoJob, PrepareJob, ReferenceSource};
use uf_prior::triangulate::TriangulateConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Scene directory (images and cameras are enough).
    #[arg(long)]
    scene: PathBuf,
    /// Depth Anything V2 weights (safetensors, official names); writes mono/ as disparity.
    #[arg(long)]
    depth_model: Option<PathBuf>,
    /// Encoder of the weights (vits, vitb, vitl); read from the file when omitted.
    #[arg(long)]
    encoder: Option<String>,
    /// Network input size: shorter side in pixels (official default 518).
    #[arg(long, default_value_t = 518)]
    input_size: usize,
    /// Reference geometry: `triangulate`, `none`, a PLY (x y z [confidence] [frame]), a COLMAP
    /// sparse model directory, or MASt3R-SfM output as the public UniFusion code writes it (a
    /// folder with cameras.json and pointmaps/, or frame_<NNNNN>/mast3r_sfm/ per frame).
    #[arg(long, default_value = "triangulate")]
    reference: String,
    /// Triangulation: do not follow matches through time.
    #[arg(long)]
    no_temporal: bool,
    /// Triangulation: also seed every N-th pixel with texture, not only corners (0 = corners
    /// only). By default the spacing that gives ~768 seeds per image (4 px at 128x96, 9 px at
    /// 320x180): more points on surfaces without corners, for several times the time.
    #[arg(long)]
    grid: Option<usize>,
    /// Triangulation: require a third camera for every point (by default a two-view match that
    /// passes a left-right check is kept where no third camera sees it).
    #[arg(long)]
    three_view: bool,
}

pub fn run(a: Args) -> Result<()> {
    if a.encoder.is_some() && a.depth_model.is_none() {
        bail!("--encoder needs --depth-model");
    }
    let mono = a.depth_model.map(|weights| MonoJob { weights, encoder: a.encoder, input_size: a.input_size });
    let reference = match a.reference.as_str() {
        "none" => ReferenceSource::Keep,
        "triangulate" => ReferenceSource::Triangulate(TriangulateConfig {
            track_radius: if a.no_temporal { 0 } else { TriangulateConfig::default().track_radius },
            grid: a.grid.unwrap_or(0),
            grid_seeds: if a.grid == Some(0) { 0 } else { TriangulateConfig::default().grid_seeds },
            mutual_two_view: !a.three_view,
            ..Default::default()
        }),
        other => ReferenceSource::Import(PathBuf::from(other)),
    };
    let summary = uf_pipeline::prepare::run(&PrepareJob { scene: a.scene, mono, reference })?;
    summary.lines.iter().for_each(|l| println!("{l}"));
    Ok(())
}
