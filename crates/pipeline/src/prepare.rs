//! The inputs Stage 1 needs, from images and cameras alone, as a job: the monocular prior by
//! Depth Anything V2 (feature `dav2`) into `mono/`, and reference geometry into `reference/`
//! (triangulated from the training images, or imported from a PLY / COLMAP model).

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use uf_io::Scene;
use uf_prior::reference;
use uf_prior::triangulate::TriangulateConfig;

/// Depth Anything V2 inference for every training view and frame.
#[derive(Clone, Debug)]
pub struct MonoJob {
    /// Weights (safetensors, official names).
    pub weights: PathBuf,
    /// Encoder name (vits, vitb, vitl); read from the weights when None.
    pub encoder: Option<String>,
    /// Network input size, shorter side in pixels (official default 518).
    pub input_size: usize,
}

/// Where the reference geometry comes from.
#[derive(Clone, Debug)]
pub enum ReferenceSource {
    /// Leave `reference/` as it is.
    Keep,
    /// Triangulate matches between the training images (`uf_prior::triangulate`).
    Triangulate(TriangulateConfig),
    /// A PLY (x y z [confidence], optionally per frame), a COLMAP sparse model directory, or
    /// MASt3R-SfM output (one run, or `frame_<NNNNN>/` runs: `uf_prior::mast3r`).
    Import(PathBuf),
}

#[derive(Clone, Debug)]
pub struct PrepareJob {
    pub scene: PathBuf,
    pub mono: Option<MonoJob>,
    pub reference: ReferenceSource,
}

/// What a prepare run did, one line per part, as `prepare` prints them.
#[derive(Clone, Debug, Default)]
pub struct PrepareSummary {
    pub lines: Vec<String>,
}

/// Runs the job on the scene, holding its lock (prepare rewrites `mono/` and `reference/`
/// inside it: one prepare at a time), and checks that the prepared scene still validates.
pub fn run(job: &PrepareJob) -> Result<PrepareSummary> {
    let mut scene = Scene::open(&job.scene)?;
    let _lock = uf_io::run_dir::lock(&job.scene)?;
    let mut out = PrepareSummary::default();
    if let Some(m) = &job.mono {
        out.lines.push(mono(&mut scene, m)?);
    }
    let train = scene.train_indices();
    match &job.reference {
        ReferenceSource::Keep => {}
        ReferenceSource::Triangulate(cfg) => {
            let summary = reference::triangulated(&scene, &train, cfg)?;
            out.lines.push(format!("reference: {}", serde_json::to_string(&summary)?));
        }
        ReferenceSource::Import(p) => out.lines.push(reference::import(&scene, &train, p)?.line(p)),
    }
    Scene::open(&job.scene).context("the prepared scene does not validate")?;
    Ok(out)
}

#[cfg(feature = "dav2")]
/// Writes mono/ for every training view and sets (in memory and on disk) mono_kind.
fn mono(scene: &mut Scene, job: &MonoJob) -> Result<String> {
    use uf_prior::dav2::{DepthAnything, Encoder};
    let enc = job.encoder.as_deref().map(|s| s.parse::<Encoder>()).transpose().map_err(anyhow::Error::msg)?;
    let model = DepthAnything::load(&job.weights, enc)?;
    let views: Vec<(usize, usize)> = scene.train_indices().into_iter().flat_map(|c| (0..scene.frames()).map(move |f| (c, f))).collect();
    let pb = crate::progress::bar(views.len() as u64, "depth");
    // mono/ is staged and swapped in whole: an interrupted run keeps the previous priors.
    let staged = uf_io::atomic::StagedDir::new(&scene.layout.mono_dir())?;
    let staged_layout = uf_io::scene::Layout { root: staged.root.clone() };
    for &(c, f) in &views {
        let img = scene.image(c, f)?;
        let name = &scene.cameras[c].name;
        let path = staged_layout.mono(name, f);
        let d = model.infer(&img, job.input_size).map_err(|e| anyhow::anyhow!("{}: inference failed: {e}", path.display()))?;
        if d.iter().any(|v| !v.is_finite()) {
            bail!("{}: the network produced non-finite disparity", path.display());
        }
        uf_io::arrays::write_f32_2d(&path, &d)?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    staged.keep_others()?;
    staged.commit()?;
    scene.json.mono_kind = uf_io::MonoKind::Disparity;
    uf_io::scene::write_scene_json(scene.root(), &scene.json)?;
    Ok(format!("mono: {} disparity maps from {}", views.len(), job.weights.display()))
}

#[cfg(not(feature = "dav2"))]
fn mono(_: &mut Scene, job: &MonoJob) -> Result<String> {
    bail!(
        "{}: this build has no Depth Anything V2 support; rebuild with `cargo build --release -p unifusion --features dav2`",
        job.weights.display()
    )
}
