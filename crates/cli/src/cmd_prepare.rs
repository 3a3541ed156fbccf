//! `unifusion prepare`: the inputs Stage 1 needs, from images and cameras alone — the
//! monocular prior by Depth Anything V2 (feature `dav2`) and reference geometry by triangulation
//! (or from a PLY / COLMAP model).

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use uf_io::Scene;
use uf_prior::reference;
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
    /// Reference geometry: `triangulate`, `none`, a PLY (x y z [confidence]) or a COLMAP sparse
    /// model directory.
    #[arg(long, default_value = "triangulate")]
    reference: String,
    /// Triangulation: do not follow matches through time.
    #[arg(long)]
    no_temporal: bool,
    /// Triangulation: also seed every N-th pixel with texture, not only corners (0 = corners
    /// only; slower, more points on surfaces without corners).
    #[arg(long, default_value_t = 0)]
    grid: usize,
    /// Triangulation: require a third camera for every point (by default a two-view match that
    /// passes a left-right check is kept where no third camera sees it).
    #[arg(long)]
    three_view: bool,
}

pub fn run(a: Args) -> Result<()> {
    let mut scene = Scene::open(&a.scene)?;
    // prepare rewrites reference/ and mono/ inside the scene: one prepare at a time.
    let _lock = uf_io::run_dir::lock(&a.scene)?;
    if let Some(w) = &a.depth_model {
        mono(&mut scene, w, a.encoder.as_deref(), a.input_size)?;
    } else if a.encoder.is_some() {
        bail!("--encoder needs --depth-model");
    }
    let train = scene.train_indices();
    match a.reference.as_str() {
        "none" => {}
        "triangulate" => {
            let cfg = TriangulateConfig {
                track_radius: if a.no_temporal { 0 } else { TriangulateConfig::default().track_radius },
                grid: a.grid,
                mutual_two_view: !a.three_view,
                ..Default::default()
            };
            let summary = reference::triangulated(&scene, &train, &cfg)?;
            println!("reference: {}", serde_json::to_string(&summary)?);
        }
        other => {
            let p = PathBuf::from(other);
            let (n, per_frame) = reference::imported(&scene, &train, &p)?;
            let kind = if per_frame { "per frame" } else { "static, every frame" };
            println!("reference: {n} points ({kind}) from {}", p.display());
        }
    }
    Scene::open(&a.scene).context("the prepared scene does not validate")?;
    Ok(())
}

#[cfg(feature = "dav2")]
/// Writes mono/ for every training view and sets (in memory and on disk) mono_kind.
fn mono(scene: &mut Scene, weights: &std::path::Path, encoder: Option<&str>, input_size: usize) -> Result<()> {
    use uf_prior::dav2::{DepthAnything, Encoder};
    let enc = encoder.map(|s| s.parse::<Encoder>()).transpose().map_err(anyhow::Error::msg)?;
    let model = DepthAnything::load(weights, enc)?;
    let views: Vec<(usize, usize)> = scene.train_indices().into_iter().flat_map(|c| (0..scene.frames()).map(move |f| (c, f))).collect();
    let pb = uf_pipeline::progress::bar(views.len() as u64, "depth");
    // mono/ is staged and swapped in whole: an interrupted run keeps the previous priors.
    let staged = uf_io::atomic::StagedDir::new(&scene.layout.mono_dir())?;
    let staged_layout = uf_io::scene::Layout { root: staged.root.clone() };
    for &(c, f) in &views {
        let img = scene.image(c, f)?;
        let name = &scene.cameras[c].name;
        let path = staged_layout.mono(name, f);
        let d = model.infer(&img, input_size).map_err(|e| anyhow::anyhow!("{}: inference failed: {e}", path.display()))?;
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
    println!("mono: {} disparity maps from {}", views.len(), weights.display());
    Ok(())
}

#[cfg(not(feature = "dav2"))]
fn mono(_: &mut Scene, weights: &std::path::Path, _: Option<&str>, _: usize) -> Result<()> {
    bail!(
        "{}: this build has no Depth Anything V2 support; rebuild with `cargo build --release -p unifusion --features dav2`",
        weights.display()
    )
}
