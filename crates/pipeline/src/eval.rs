//! `eval` as functions with typed results: two images, an alignment output against a scene's
//! ground-truth depth, or a folder of renders against a scene's images. Each result serialises
//! to the JSON `eval --out` writes.

use anyhow::{bail, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use uf_io::layout::{AlignDir, RenderDir};
use uf_io::{RgbImage, Scene};
use uf_metrics::coverage::CoverageShare;

#[derive(Clone, Debug, Serialize)]
pub struct ImagePair {
    pub psnr: f64,
    pub ssim: f64,
    /// None when no LPIPS weights were given (`--lpips` or `UNIFUSION_LPIPS`).
    pub lpips: Option<f64>,
}

/// PSNR, SSIM and (with weights) LPIPS of image `b` against image `a` (same size).
pub fn images(a: &Path, b: &Path, lpips: Option<&Path>) -> Result<ImagePair> {
    let x = RgbImage::read(a, None)?;
    let y = RgbImage::read(b, Some((x.width, x.height)))?;
    let net = uf_metrics::lpips::from_env(lpips).map_err(anyhow::Error::msg)?;
    Ok(ImagePair {
        psnr: uf_metrics::psnr(&x.data, &y.data),
        ssim: uf_metrics::ssim(&x.data, &y.data, x.width, x.height, 3),
        lpips: net.map(|n| n.distance(&x.data, &y.data, x.width, x.height)),
    })
}

#[derive(Clone, Debug, Serialize)]
pub struct ViewDepth {
    pub camera: String,
    pub frame: usize,
    pub abs_rel: f64,
    pub delta1: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct AlignedDepth {
    /// Over every pixel with ground truth of every training view and frame.
    pub abs_rel: f64,
    pub delta1: f64,
    #[serde(skip)]
    pub pixels: usize,
    pub per_view: Vec<ViewDepth>,
    /// Per training camera, the shares of its pixels no other training camera confirms
    /// (`uf_metrics::coverage`), by the aligned depth and by ground truth.
    pub coverage: BTreeMap<String, CoverageShare>,
    pub coverage_gt: BTreeMap<String, CoverageShare>,
}

/// AbsRel and delta < 1.25 of an alignment output against the scene's ground-truth depth.
pub fn aligned(scene_dir: &Path, align: &Path) -> Result<AlignedDepth> {
    let scene = Scene::open(scene_dir)?;
    let dir = AlignDir::new(align);
    // Totals from each chart's sums (AbsRel and delta are means over pixels), so that the
    // maps are held once, for the coverage.
    let (mut per_view, mut sum_rel, mut sum_delta, mut pixels) = (Vec::new(), 0.0, 0.0, 0usize);
    let (mut maps_p, mut maps_g) = (Vec::new(), Vec::new());
    for c in scene.train_indices() {
        let (mut mp, mut mg) = (Vec::new(), Vec::new());
        for f in 0..scene.frames() {
            let cam = &scene.cameras[c];
            let p = uf_io::arrays::read_f32_2d(&dir.depth(&cam.name, f), Some((cam.height, cam.width)))?;
            let Some(g) = scene.gt_depth(c, f)? else { bail!("{}: the scene has no ground-truth depth", scene_dir.display()) };
            let (p, g): (Vec<f32>, Vec<f32>) = (p.iter().copied().collect(), g.iter().copied().collect());
            let st = uf_metrics::abs_rel_delta(&p, &g);
            per_view.push(ViewDepth { camera: cam.name.clone(), frame: f, abs_rel: st.abs_rel, delta1: st.delta1 });
            (sum_rel, sum_delta, pixels) =
                (sum_rel + st.abs_rel * st.pixels as f64, sum_delta + st.delta1 * st.pixels as f64, pixels + st.pixels);
            mp.push(p);
            mg.push(g);
        }
        maps_p.push(mp);
        maps_g.push(mg);
    }
    let n = pixels.max(1) as f64;
    let cams: Vec<&uf_geom::Camera> = scene.train_indices().into_iter().map(|c| &scene.cameras[c]).collect();
    let shares = |maps: &[Vec<Vec<f32>>]| -> BTreeMap<String, CoverageShare> {
        let d: Vec<Vec<&[f32]>> = maps.iter().map(|v| v.iter().map(|m| m.as_slice()).collect()).collect();
        uf_metrics::coverage::shares(&cams, &d)
    };
    let (coverage, coverage_gt) = (shares(&maps_p), shares(&maps_g));
    Ok(AlignedDepth { abs_rel: sum_rel / n, delta1: sum_delta / n, pixels, per_view, coverage, coverage_gt })
}

#[derive(Clone, Debug, Serialize)]
pub struct RenderScores {
    pub psnr: f64,
    pub ssim: f64,
    pub images: usize,
    /// The colour a scene's RGBA images were composited onto for the comparison (None: the
    /// scene has no alpha, or neither the renders nor the caller named a background, and the
    /// stored images were used as they are).
    pub background: Option<[f64; 3]>,
}

/// Mean PSNR and SSIM of the renders in `renders` (`<camera>/<frame>.png`, any subset of the
/// scene's cameras and frames) against the scene's images. Where the scene keeps its images'
/// alpha (`alpha/`), the images are composited onto the renders' background: `background` when
/// given, else the one their `render.json` records (`render` and `train` write it).
pub fn renders(scene_dir: &Path, renders: &Path, background: Option<[f64; 3]>) -> Result<RenderScores> {
    let scene = Scene::open(scene_dir)?;
    let dir = RenderDir::new(renders);
    let info = dir.info();
    let recorded = if info.exists() {
        let text = uf_io::limits::read_text(&info)?;
        let ri: uf_io::layout::RenderInfo =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: invalid render.json: {e}", info.display()))?;
        if !ri.background.iter().all(|v| (0.0..=1.0).contains(v)) {
            bail!("{}: background must lie in [0, 1], got {:?}", info.display(), ri.background);
        }
        Some(ri.background)
    } else {
        None
    };
    let bg = background.or(recorded);
    let has_alpha = !scene.cameras.is_empty() && scene.alpha(0, 0)?.is_some();
    if has_alpha && bg.is_none() {
        eprintln!(
            "note: {} keeps its images' alpha but {} records no background (no render.json); scoring against the stored images (give --background)",
            scene_dir.display(),
            renders.display()
        );
    }
    let (mut ps, mut ss, mut n) = (0.0, 0.0, 0);
    for (c, cam) in scene.cameras.iter().enumerate() {
        for f in 0..scene.frames() {
            let p = dir.image(&cam.name, f);
            if !p.exists() {
                continue;
            }
            let x = RgbImage::read(&p, Some((cam.width, cam.height)))?;
            let y = match bg {
                Some(b) => scene.image_over(c, f, b.map(|v| v as f32))?.0,
                None => scene.image(c, f)?,
            };
            ps += uf_metrics::psnr(&x.data, &y.data);
            ss += uf_metrics::ssim(&x.data, &y.data, cam.width, cam.height, 3);
            n += 1;
        }
    }
    if n == 0 {
        bail!("{}: no renders named <camera>/<frame>.png for this scene", renders.display());
    }
    let background = if has_alpha { bg } else { None };
    Ok(RenderScores { psnr: ps / n as f64, ssim: ss / n as f64, images: n, background })
}
