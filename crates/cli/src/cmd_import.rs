//! `unifusion import` (nerfstudio / COLMAP / LLFF into a scene directory) and `unifusion check`.

use anyhow::{bail, Result};
use std::path::PathBuf;
use uf_io::import::{self, Background};

#[derive(clap::Args)]
pub struct Args {
    /// A nerfstudio / Blender transforms.json (OpenGL camera axes). For transforms_train.json the
    /// sibling transforms_val/test.json become the test split.
    #[arg(long, conflicts_with_all = ["colmap", "d3dgs"])]
    nerfstudio: Option<PathBuf>,
    /// A Dynamic 3D Gaussians capture directory (train_meta.json, test_meta.json, ims/, seg/;
    /// e.g. the CMU Panoptic sequences): train / test cameras from the two files, foreground
    /// masks as the dynamic-region masks.
    #[arg(long, conflicts_with = "colmap")]
    d3dgs: Option<PathBuf>,
    /// Frames to import, A:B or A:B:step (B exclusive; --d3dgs).
    #[arg(long, value_parser = import::d3dgs::FrameRange::parse)]
    frames: Option<import::d3dgs::FrameRange>,
    /// Shrink images by this integer factor (--d3dgs; intrinsics scaled to match).
    #[arg(long, default_value_t = 1)]
    downscale: usize,
    /// A COLMAP sparse model directory (cameras, images, points3D as .bin or .txt).
    #[arg(long, requires = "images")]
    colmap: Option<PathBuf>,
    /// Image folder for --colmap.
    #[arg(long)]
    images: Option<PathBuf>,
    /// LLFF poses_bounds.npy, used when the COLMAP model has no images file.
    #[arg(long)]
    llff: Option<PathBuf>,
    /// Put every N-th image in the test split (COLMAP/LLFF; 0 = none; LLFF convention is 8).
    #[arg(long, default_value_t = 0)]
    test_every: usize,
    /// Background for RGBA images.
    #[arg(long, default_value = "white", value_parser = ["white", "black"])]
    background: String,
    /// Output scene directory (new or empty).
    #[arg(long)]
    out: PathBuf,
    /// Write into a non-empty --out anyway (files of an earlier scene there may be replaced).
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    let bg = if a.background == "black" { Background::Black } else { Background::White };
    if a.d3dgs.is_none() && (a.frames.is_some() || a.downscale != 1) {
        bail!("--frames and --downscale apply to --d3dgs imports");
    }
    // The output must not be where the capture is read from, nor an existing scene or other
    // folder (an import that fails half-way would leave it mixed) unless asked.
    for src in [&a.colmap, &a.images].into_iter().flatten() {
        uf_io::limits::output_outside(&a.out, src, "input")?;
    }
    let non_empty = std::fs::read_dir(&a.out).map(|mut d| d.next().is_some()).unwrap_or(false);
    if non_empty && !a.force {
        bail!("{}: is not empty (it may hold another scene); choose a new --out or pass --force", a.out.display());
    }
    let rep = match (&a.nerfstudio, &a.colmap, &a.d3dgs) {
        (Some(t), None, None) => import::import_nerfstudio(t, &a.out, bg)?,
        (None, Some(s), None) => import::import_colmap(s, a.images.as_deref().unwrap(), a.llff.as_deref(), &a.out, a.test_every)?,
        (None, None, Some(d)) => import::import_d3dgs(d, &a.out, a.frames.unwrap_or(import::d3dgs::FrameRange::ALL), a.downscale)?,
        _ => bail!("give --nerfstudio <transforms.json>, --colmap <sparse dir> --images <dir> or --d3dgs <dir>"),
    };
    for n in &rep.notes {
        println!("note: {n}");
    }
    // Re-open to validate what was written.
    let scene = uf_io::Scene::open(&a.out)?;
    println!(
        "wrote {}: {} cameras ({} train), {} frame(s), {} sparse points",
        a.out.display(),
        rep.cameras,
        scene.train_indices().len(),
        rep.frames,
        rep.points
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Scene directory.
    #[arg(long)]
    scene: PathBuf,
}

pub fn check(a: CheckArgs) -> Result<()> {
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
