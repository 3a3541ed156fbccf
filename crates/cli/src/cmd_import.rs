//! `unifusion import`: nerfstudio / COLMAP / LLFF / Dynamic 3D Gaussians / videos / Neural 3D
//! Video into a scene directory.

use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use uf_io::import::{self, Background};

#[derive(clap::Args)]
pub struct Args {
    /// A nerfstudio / Blender transforms.json (OpenGL camera axes). For transforms_train.json the
    /// sibling transforms_val/test.json become the test split.
    #[arg(long)]
    nerfstudio: Option<PathBuf>,
    /// A Dynamic 3D Gaussians capture directory (train_meta.json, test_meta.json, ims/, seg/;
    /// e.g. the CMU Panoptic sequences): train / test cameras from the two files, foreground
    /// masks as the dynamic-region masks.
    #[arg(long)]
    d3dgs: Option<PathBuf>,
    /// A folder of synchronised videos, one per camera, named by camera (needs --cameras and
    /// ffmpeg on PATH); frames are matched by index.
    #[arg(long, requires = "cameras")]
    videos: Option<PathBuf>,
    /// Calibration of --videos: a COLMAP sparse model (image names = video names) or a JSON
    /// file of scene.json camera entries with optional `model` / `params` (distortion).
    #[arg(long)]
    cameras: Option<PathBuf>,
    /// A Neural 3D Video scene (poses_bounds.npy + camNN.mp4; cam00 held out).
    #[arg(long)]
    n3dv: Option<PathBuf>,
    /// Frames to import, A:B or A:B:step (B exclusive; the sources with time: --d3dgs,
    /// --videos, --n3dv).
    #[arg(long, value_parser = import::d3dgs::FrameRange::parse)]
    frames: Option<import::d3dgs::FrameRange>,
    /// Shrink images by this integer factor (every importer; intrinsics scaled to match).
    #[arg(long, default_value_t = 1)]
    downscale: usize,
    /// A COLMAP sparse model directory (cameras, images, points3D as .bin or .txt).
    #[arg(long, requires = "images")]
    colmap: Option<PathBuf>,
    /// Image folder for --colmap.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Output image size WxH (--colmap, --videos, --n3dv), before --downscale: every camera becomes a pinhole camera of this size,
    /// its intrinsics scaled to it and its lens distortion removed (default: the images' size).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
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
    let timed = a.d3dgs.is_some() || a.videos.is_some() || a.n3dv.is_some();
    if a.size.is_some() && !(a.colmap.is_some() || a.videos.is_some() || a.n3dv.is_some()) {
        bail!("--size applies to --colmap, --videos and --n3dv imports");
    }
    if a.frames.is_some() && !timed {
        bail!("--frames applies to the sources with time (--d3dgs, --videos, --n3dv); this one has a single frame");
    }
    if a.cameras.is_some() && a.videos.is_none() {
        bail!("--cameras is the calibration of --videos");
    }
    // The output must not be where the capture is read from, nor an existing scene or other
    // folder (an import that fails half-way would leave it mixed) unless asked.
    for src in [&a.colmap, &a.images, &a.videos, &a.n3dv, &a.d3dgs].into_iter().flatten() {
        uf_io::limits::output_outside(&a.out, src, "input")?;
    }
    let non_empty = std::fs::read_dir(&a.out).map(|mut d| d.next().is_some()).unwrap_or(false);
    if non_empty && !a.force {
        bail!("{}: is not empty (it may hold another scene); choose a new --out or pass --force", a.out.display());
    }
    let sources = [&a.nerfstudio, &a.colmap, &a.d3dgs, &a.videos, &a.n3dv];
    if sources.iter().filter(|s| s.is_some()).count() != 1 {
        bail!("give one source: --nerfstudio <transforms.json>, --colmap <sparse dir> --images <dir>, --d3dgs <dir>, --videos <dir> --cameras <calibration> or --n3dv <dir>");
    }
    // The whole import is staged in a sibling folder and moved into place only once it opens
    // as a valid scene: an import that fails half-way (a bad image, a kill) leaves --out as it was.
    let staging = staging_dir(&a.out)?;
    let staged = (|| -> Result<import::ImportReport> {
        let st = &staging;
        let frames = a.frames.unwrap_or(import::d3dgs::FrameRange::ALL);
        let sel = import::video::Selection { frames, size: a.size, downscale: a.downscale };
        let pb = uf_pipeline::progress::bar(0, "frames");
        let progress = |done: usize, total: usize| {
            pb.set_length(total as u64);
            pb.set_position(done as u64);
        };
        let rep = if let Some(t) = &a.nerfstudio {
            import::import_nerfstudio(t, st, bg, a.downscale)?
        } else if let Some(s) = &a.colmap {
            import::import_colmap(s, a.images.as_deref().unwrap(), a.llff.as_deref(), st, a.test_every, a.size, a.downscale)?
        } else if let Some(d) = &a.d3dgs {
            import::import_d3dgs(d, st, frames, a.downscale)?
        } else if let Some(v) = &a.videos {
            import::video::import_videos(v, a.cameras.as_deref().unwrap(), st, sel, &progress)?
        } else {
            import::video::import_n3dv(a.n3dv.as_deref().unwrap(), st, sel, &progress)?
        };
        pb.finish_and_clear();
        // A staged scene that does not validate is the input's fault: name the input.
        let input = sources.iter().find_map(|s| s.as_ref()).expect("one source, checked above");
        uf_io::Scene::open(st).map_err(|e| {
            let inner = e.path.strip_prefix(st).map(|p| p.display().to_string()).unwrap_or_default();
            uf_io::Error::new(input, format!("does not make a valid scene ({inner}: {})", e.msg))
        })?;
        Ok(rep)
    })();
    let rep = match staged {
        Ok(rep) => rep,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            // Name what the user asked for, not the staging folder.
            bail!("{}", e.to_string().replace(&staging.display().to_string(), &a.out.display().to_string()));
        }
    };
    move_into_place(&staging, &a.out)?;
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

/// A fresh staging folder beside `out` (`.<name>.importing.<pid>`), after removing those of
/// imports whose process is gone.
fn staging_dir(out: &Path) -> Result<PathBuf> {
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| anyhow::anyhow!("{}: cannot create: {e}", parent.display()))?;
    let prefix = format!(".{name}.importing.");
    for e in std::fs::read_dir(parent).into_iter().flatten().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if let Some(pid) = n.strip_prefix(&prefix).and_then(|p| p.parse::<u32>().ok()) {
            if !uf_io::run_dir::alive(pid) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let st = parent.join(format!("{prefix}{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&st);
    Ok(st)
}

/// Moves a staged scene to `out`: a rename when `out` is absent or empty, else entry by entry,
/// each replacing the entry of the same name (`--force`).
fn move_into_place(staging: &Path, out: &Path) -> Result<()> {
    let err = |p: &Path, e: std::io::Error| anyhow::anyhow!("{}: cannot move the imported scene into place: {e}", p.display());
    if out.is_dir() && std::fs::read_dir(out).map(|mut d| d.next().is_none()).unwrap_or(false) {
        std::fs::remove_dir(out).map_err(|e| err(out, e))?;
    }
    if !out.exists() {
        return std::fs::rename(staging, out).map_err(|e| err(out, e));
    }
    for e in std::fs::read_dir(staging).map_err(|e| err(staging, e))?.flatten() {
        let target = out.join(e.file_name());
        if target.is_dir() {
            std::fs::remove_dir_all(&target).map_err(|e| err(&target, e))?;
        } else if target.exists() {
            std::fs::remove_file(&target).map_err(|e| err(&target, e))?;
        }
        std::fs::rename(e.path(), &target).map_err(|e| err(&target, e))?;
    }
    std::fs::remove_dir(staging).map_err(|e| err(staging, e))
}

/// "WxH" with both sides within the image limits.
fn parse_size(s: &str) -> std::result::Result<(usize, usize), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}' is not WxH"))?;
    let p = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("'{s}' is not WxH"));
    let (w, h) = (p(w)?, p(h)?);
    if w == 0 || h == 0 {
        return Err(format!("'{s}': sides must be positive"));
    }
    uf_io::limits::image_size(std::path::Path::new("--size"), w, h).map_err(|e| e.to_string())?;
    Ok((w, h))
}
