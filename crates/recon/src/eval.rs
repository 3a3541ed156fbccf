//! Rendering a trained model from scene cameras and scoring it against ground truth:
//! PSNR / SSIM on images, AbsRel of the rendered expected depth, for novel views (test
//! cameras) and novel times (held-out frames of training cameras).

use crate::config::TrainConfig;
use crate::model_io::Model;
use serde::{Deserialize, Serialize};
use std::path::Path;
use uf_io::{arrays, Error, RgbImage, Scene};
use uf_metrics::{abs_rel_delta, psnr, ssim};
use uf_splat::{render, Settings};

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct SplitMetrics {
    pub images: usize,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub ssim: f64,
    pub depth_abs_rel: Option<f64>,
    /// Dynamic-region PSNR / SSIM (mask bounding box on a 1.4x white canvas; paper appendix).
    pub dynamic_psnr: Option<f64>,
    pub dynamic_ssim: Option<f64>,
    /// LPIPS when weights are available (UNIFUSION_LPIPS), else None (skipped).
    pub lpips: Option<f64>,
}

/// Renders (camera, frame) pairs; writes `<out>/<camera>/<frame>.png` and `.depth.npy`
/// when `out` is given; returns metrics over the pairs that have ground truth.
pub fn render_and_score(
    scene: &Scene,
    model: &Model,
    pairs: &[(usize, usize)],
    bg: [f64; 3],
    out: Option<&Path>,
) -> Result<SplitMetrics, Error> {
    let mut m = SplitMetrics::default();
    let lp = uf_metrics::lpips::from_env(None).map_err(|e| Error::new(Path::new("UNIFUSION_LPIPS"), e))?;
    let mut lsum = 0.0;
    let (mut ps, mut ss, mut ds, mut dn) = (0.0, 0.0, 0.0, 0usize);
    let (mut dp, mut dss, mut dnum) = (0.0, 0.0, 0usize);
    let mut last_frame = usize::MAX;
    let mut g = model.gauss.clone();
    if let Some(dir) = out {
        let info = uf_io::layout::RenderDir::new(dir).info();
        uf_io::atomic::write_json(&info, &uf_io::layout::RenderInfo { background: bg })?;
    }
    for &(c, f) in pairs {
        if f != last_frame {
            g = model.at(f);
            last_frame = f;
        }
        let cam = &scene.cameras[c];
        let r = render(&g, cam, &Settings::new(bg));
        let img = RgbImage { width: cam.width, height: cam.height, data: r.rgb.iter().map(|&v| v as f32).collect() };
        let depth: Vec<f32> = r.depth_sum.iter().zip(&r.alpha).map(|(&d, &a)| if a > 1e-3 { (d / a) as f32 } else { 0.0 }).collect();
        if let Some(dir) = out {
            let dir = uf_io::layout::RenderDir::new(dir);
            img.write(&dir.image(&cam.name, f))?;
            arrays::write_f32_2d(&dir.depth(&cam.name, f), &arrays::from_vec(cam.height, cam.width, depth.clone()))?;
        }
        // Scored over the background it was rendered on (RGBA sources re-composited).
        let (gt, _) = scene.image_over(c, f, bg.map(|v| v as f32))?;
        ps += psnr(&img.data, &gt.data);
        ss += ssim(&img.data, &gt.data, cam.width, cam.height, 3);
        if let Some(l) = &lp {
            lsum += l.distance(&img.data, &gt.data, cam.width, cam.height);
        }
        m.images += 1;
        if let Some(mask) = scene.gt_mask(c, f)? {
            if let (Some((a, cw, ch)), Some((b, _, _))) = (
                uf_metrics::image::dynamic_crop(&img.data, &mask, cam.width, cam.height, 1.4),
                uf_metrics::image::dynamic_crop(&gt.data, &mask, cam.width, cam.height, 1.4),
            ) {
                dp += psnr(&a, &b);
                dss += if cw > 10 && ch > 10 { ssim(&a, &b, cw, ch, 3) } else { f64::NAN };
                dnum += 1;
            }
        }
        if let Some(gd) = scene.gt_depth(c, f)? {
            let gd: Vec<f32> = gd.iter().copied().collect();
            ds += abs_rel_delta(&depth, &gd).abs_rel;
            dn += 1;
        }
    }
    if m.images > 0 {
        m.psnr = ps / m.images as f64;
        m.ssim = ss / m.images as f64;
    }
    m.depth_abs_rel = (dn > 0).then(|| ds / dn as f64);
    m.lpips = (lp.is_some() && m.images > 0).then(|| lsum / m.images as f64);
    m.dynamic_psnr = (dnum > 0).then(|| dp / dnum as f64);
    m.dynamic_ssim = (dnum > 0).then(|| dss / dnum as f64).filter(|v| v.is_finite());
    Ok(m)
}

/// A trained model's `metrics.json`: how training went and the three evaluation splits.
/// Written by the pipeline after `train`, read back by `report` and `bench` through this type.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainMetrics {
    pub seconds: f64,
    pub ms_per_iter: f64,
    pub splats: usize,
    /// Splats at the start and what each density-control round did (iteration, counts).
    pub initial_splats: usize,
    pub density_rounds: Vec<(usize, crate::density::Round)>,
    pub novel_view: SplitMetrics,
    pub novel_time: Option<SplitMetrics>,
    pub train_views: SplitMetrics,
    /// Held-out scores during training (`train --test-iterations`, 3DGS's `--test_iterations`).
    #[serde(default)]
    pub test_curve: Vec<CurvePoint>,
    /// Steps that ran resident on a GPU (`uf_recon::device`); the rest ran on the CPU path.
    #[serde(default)]
    pub device_steps: usize,
}

/// The model as it stood at one iteration of a run, scored on the held-out sets.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CurvePoint {
    pub iteration: usize,
    /// Training time up to this iteration (scoring excluded).
    pub seconds: f64,
    pub splats: usize,
    pub novel_view: SplitMetrics,
    pub novel_time: Option<SplitMetrics>,
}

/// The evaluation protocol's three sets of (camera, frame) pairs.
pub struct Protocol {
    /// Held-out cameras at every frame (novel views).
    pub novel_view: Vec<(usize, usize)>,
    /// Training cameras at the held-out frames (novel times; empty without a frame hold-out).
    pub novel_time: Vec<(usize, usize)>,
    /// Training cameras at the training frames (does the model fit what it saw).
    pub train_views: Vec<(usize, usize)>,
}

impl Protocol {
    pub fn new(scene: &Scene, cfg: &TrainConfig) -> Protocol {
        let frames = scene.frames();
        let train_frames = crate::train::train_frames(cfg, frames);
        let test = scene.split_indices(uf_geom::Split::Test);
        let train = scene.train_indices();
        Protocol {
            novel_view: test.iter().flat_map(|&c| (0..frames).map(move |f| (c, f))).collect(),
            novel_time: train.iter().flat_map(|&c| (0..frames).filter(|f| !train_frames.contains(f)).map(move |f| (c, f))).collect(),
            train_views: train.iter().flat_map(|&c| train_frames.iter().map(move |&f| (c, f))).collect(),
        }
    }

    /// Scores `model` on the three sets; the novel-view renders go to `renders` when given.
    /// Returns (novel view, novel time, training views).
    pub fn score(
        &self,
        scene: &Scene,
        model: &Model,
        bg: [f64; 3],
        renders: Option<&Path>,
    ) -> Result<(SplitMetrics, Option<SplitMetrics>, SplitMetrics), Error> {
        let (novel_view, novel_time) = self.score_held_out(scene, model, bg, renders)?;
        let train_views = render_and_score(scene, model, &self.train_views, bg, None)?;
        Ok((novel_view, novel_time, train_views))
    }

    /// Scores `model` on the held-out sets only: (novel view, novel time).
    pub fn score_held_out(
        &self,
        scene: &Scene,
        model: &Model,
        bg: [f64; 3],
        renders: Option<&Path>,
    ) -> Result<(SplitMetrics, Option<SplitMetrics>), Error> {
        let novel_view = render_and_score(scene, model, &self.novel_view, bg, renders)?;
        let novel_time = if self.novel_time.is_empty() { None } else { Some(render_and_score(scene, model, &self.novel_time, bg, None)?) };
        Ok((novel_view, novel_time))
    }
}
