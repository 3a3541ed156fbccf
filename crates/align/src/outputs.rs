//! Stage 1 outputs (docs/INTERFACES.md): aligned depth and confidence per (camera, frame) in scene
//! units, a fused coloured point cloud per frame, and metrics.json with the loss curve and,
//! for the affine initialisation and for the aligned depth: the direct alignment metrics
//! without ground truth (every scene), and depth and direct alignment metrics against ground
//! truth when the scene has it.

use crate::optimize::State;
use crate::problem::Problem;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use uf_io::{arrays, ply::PointCloud, Error, Scene};
use uf_metrics::coverage::CoverageShare;
use uf_metrics::{
    abs_rel_delta, consistency, depth::covisible, flow_warped_error, order_violation_rate, reprojection_consistency, Consistency,
    DepthStats, View,
};

/// Relative tolerance of the depth-order violation rate (docs/METHOD.md §3).
pub const ORDER_TOL: f64 = 0.02;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GtMetrics {
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub abs_rel: f64,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub delta1: f64,
    /// Static-pixel AbsRel / dynamic-pixel AbsRel (dynamic mask).
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub abs_rel_static: f64,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub abs_rel_dynamic: f64,
    /// AbsRel on the pixels ground truth shows to at least one other training camera (where
    /// cross-view terms and a triangulated reference can reach), on the pixels no other
    /// training camera sees (where only the prior's shape and the chart's fit decide), and
    /// the covisible pixels' share.
    #[serde(default = "uf_metrics::json::nan", deserialize_with = "uf_metrics::json::nan_if_null")]
    pub abs_rel_covisible: f64,
    #[serde(default = "uf_metrics::json::nan", deserialize_with = "uf_metrics::json::nan_if_null")]
    pub abs_rel_single_view: f64,
    #[serde(default = "uf_metrics::json::nan", deserialize_with = "uf_metrics::json::nan_if_null")]
    pub covisible_share: f64,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub order_violation: f64,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub reprojection_px: f64,
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub flow_warped: f64,
    /// Flow-warped error on static pixels only: temporal flicker.
    #[serde(deserialize_with = "uf_metrics::json::nan_if_null")]
    pub flicker: f64,
}

/// The scene's ground truth over `p`'s charts (chart order v * frames + f), read once and
/// shared by every metric computed against it.
pub struct GroundTruth {
    pub depth: Vec<Vec<f32>>,
    /// Dynamic-pixel masks, where the scene has them.
    pub masks: Vec<Option<Vec<bool>>>,
    /// Optical flow from frame f to f + 1 (None for the last frame or where absent).
    pub flow: Vec<Option<Vec<f32>>>,
}

impl GroundTruth {
    /// None when a chart has no ground-truth depth.
    pub fn read(scene: &Scene, p: &Problem) -> Result<Option<GroundTruth>, Error> {
        let t = p.frames;
        let mut g = GroundTruth { depth: Vec::new(), masks: Vec::new(), flow: Vec::new() };
        for &sv in &p.scene_views {
            for f in 0..t {
                match scene.gt_depth(sv, f)? {
                    Some(d) => g.depth.push(d.iter().copied().collect()),
                    None => return Ok(None),
                }
                g.masks.push(scene.gt_mask(sv, f)?);
                let flow = if f + 1 < t { scene.gt_flow(sv, f)? } else { None };
                g.flow.push(flow.map(|fl| fl.iter().copied().collect()));
            }
        }
        Ok(Some(g))
    }
}

/// Metrics of a set of depth maps (scene units, chart order of `p`) against ground truth.
pub fn gt_metrics(scene: &Scene, p: &Problem, depths: &[Vec<f32>]) -> Result<Option<GtMetrics>, Error> {
    Ok(GroundTruth::read(scene, p)?.map(|g| gt_metrics_of(p, &g, depths)))
}

/// `gt_metrics` with the ground truth already read.
pub fn gt_metrics_of(p: &Problem, g: &GroundTruth, depths: &[Vec<f32>]) -> GtMetrics {
    let nv = p.views.len();
    let t = p.frames;
    let (gts, masks) = (&g.depth, &g.masks);
    let (mut pr, mut gt, mut prs, mut gs, mut prd, mut gd) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for (ci, d) in depths.iter().enumerate() {
        pr.extend_from_slice(d);
        gt.extend_from_slice(&gts[ci]);
        if let Some(m) = &masks[ci] {
            for (i, &dy) in m.iter().enumerate() {
                if dy {
                    prd.push(d[i]);
                    gd.push(gts[ci][i]);
                } else {
                    prs.push(d[i]);
                    gs.push(gts[ci][i]);
                }
            }
        }
    }
    let all: DepthStats = abs_rel_delta(&pr, &gt);
    let (mut viol, mut rep) = (0.0, 0.0);
    let (mut prc, mut gc, mut pr1, mut g1) = (vec![], vec![], vec![], vec![]);
    for f in 0..t {
        let views: Vec<View> = (0..nv).map(|v| View { cam: &p.cams[v], depth: &depths[v * t + f] }).collect();
        viol += order_violation_rate(&views, ORDER_TOL);
        let gviews: Vec<View> = (0..nv).map(|v| View { cam: &p.cams[v], depth: &gts[v * t + f] }).collect();
        let mut pairs = Vec::new();
        for a in 0..nv {
            let mut seen = vec![false; gts[a * t + f].len()];
            for b in 0..nv {
                if a != b {
                    let px = covisible(&gviews[a], &gviews[b]);
                    px.iter().for_each(|&(i, _)| seen[i] = true);
                    pairs.push((a, b, px.into_iter().step_by(3).collect::<Vec<_>>()));
                }
            }
            let (d, g) = (&depths[a * t + f], &gts[a * t + f]);
            for (i, &s) in seen.iter().enumerate() {
                let (pv, gv) = if s { (&mut prc, &mut gc) } else { (&mut pr1, &mut g1) };
                pv.push(d[i]);
                gv.push(g[i]);
            }
        }
        let cams: Vec<&uf_geom::Camera> = p.cams.iter().collect();
        let ds: Vec<&[f32]> = (0..nv).map(|v| depths[v * t + f].as_slice()).collect();
        rep += reprojection_consistency(&pairs, &cams, &ds);
    }
    let (mut fw, mut fwn, mut fl, mut fln) = (0.0, 0usize, 0.0, 0usize);
    for v in 0..nv {
        for f in 0..t.saturating_sub(1) {
            let (a, b) = (v * t + f, v * t + f + 1);
            let Some(flow) = &g.flow[a] else { continue };
            let (w, h) = (p.cams[v].width, p.cams[v].height);
            let (e, n) = flow_warped_error(&depths[a], &depths[b], &gts[a], &gts[b], flow, w, h, None);
            fw += e * n as f64;
            fwn += n;
            if let Some(m) = &masks[a] {
                let stat: Vec<bool> = m.iter().map(|&d| !d).collect();
                let (e, n) = flow_warped_error(&depths[a], &depths[b], &gts[a], &gts[b], flow, w, h, Some(&stat));
                fl += e * n as f64;
                fln += n;
            }
        }
    }
    let (covis, single) = (abs_rel_delta(&prc, &gc), abs_rel_delta(&pr1, &g1));
    GtMetrics {
        abs_rel: all.abs_rel,
        delta1: all.delta1,
        abs_rel_static: abs_rel_delta(&prs, &gs).abs_rel,
        abs_rel_dynamic: abs_rel_delta(&prd, &gd).abs_rel,
        abs_rel_covisible: covis.abs_rel,
        abs_rel_single_view: single.abs_rel,
        covisible_share: covis.pixels as f64 / (covis.pixels + single.pixels).max(1) as f64,
        order_violation: viol / t as f64,
        reprojection_px: rep / t as f64,
        flow_warped: fw / fwn.max(1) as f64,
        flicker: fl / fln.max(1) as f64,
    }
}

/// Pixel stride of the cross-view terms of the ground-truth-free metrics (every 2nd pixel:
/// the mean is stable to ~1e-3 and the cost halves on long sequences).
const CONSISTENCY_STRIDE: usize = 2;

/// The images of `p`'s views, `[view][frame]`, read once for the point colours and the
/// static-pixel test of the metrics without ground truth.
pub fn view_images(scene: &Scene, p: &Problem) -> Result<Vec<Vec<uf_io::RgbImage>>, Error> {
    (0..p.views.len()).map(|v| (0..p.frames).map(|f| scene.image(p.scene_views[v], f)).collect()).collect()
}

/// Depth maps (chart order of `p`) through `temporal_median::filter` with the views' images
/// (`view_images`) and `p.cfg`'s window and colour scale, one view per task.
pub fn temporal_median(p: &Problem, images: &[Vec<uf_io::RgbImage>], depths: &[Vec<f32>]) -> Vec<Vec<f32>> {
    // Charts are view-major (v * t + f): each view's frames are one contiguous run.
    depths
        .par_chunks(p.frames)
        .zip(images.par_iter())
        .zip(p.cams.par_iter())
        .flat_map_iter(|((seq, imgs), cam)| {
            let rgb: Vec<&[f32]> = imgs.iter().map(|i| i.data.as_slice()).collect();
            let c = &p.cfg;
            crate::temporal_median::filter(
                seq,
                &rgb,
                cam.width,
                cam.height,
                c.temporal_median_frames,
                c.temporal_median_radius,
                c.temporal_median_colour,
            )
        })
        .collect()
}

/// The ground-truth-free direct alignment metrics (`uf_metrics::consistency`) of depth maps in
/// scene units, chart order of `p`, with the views' images (`view_images`).
pub fn consistency_metrics(p: &Problem, images: &[Vec<uf_io::RgbImage>], depths: &[Vec<f32>]) -> Consistency {
    let (nv, t) = (p.views.len(), p.frames);
    let cams: Vec<&uf_geom::Camera> = p.cams.iter().collect();
    let d: Vec<Vec<&[f32]>> = (0..nv).map(|v| (0..t).map(|f| depths[v * t + f].as_slice()).collect()).collect();
    let im: Vec<Vec<&[f32]>> = images.iter().map(|per| per.iter().map(|x| x.data.as_slice()).collect()).collect();
    consistency(&cams, &d, &im, ORDER_TOL, CONSISTENCY_STRIDE)
}

/// Per camera, the shares of its pixels no other training camera confirms by `depths` (scene
/// units, chart order of `p`; `uf_metrics::coverage`).
pub fn coverage_of(p: &Problem, depths: &[Vec<f32>]) -> BTreeMap<String, CoverageShare> {
    let t = p.frames;
    let cams: Vec<&uf_geom::Camera> = p.cams.iter().collect();
    let d: Vec<Vec<&[f32]>> = (0..p.views.len()).map(|v| (0..t).map(|f| depths[v * t + f].as_slice()).collect()).collect();
    uf_metrics::coverage::shares(&cams, &d)
}

/// Converts normalised depths to scene units as f32 (finite, positive).
pub fn to_scene_units(p: &Problem, d: &[f64]) -> Vec<f32> {
    d.iter().map(|&z| (z / p.norm.scale).clamp(1e-6, 1e6) as f32).collect()
}

/// An alignment output's `metrics.json`, written by `write_outputs` and read back by `report`
/// and `bench` through this type.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AlignMetrics {
    pub preset: String,
    pub config: crate::AlignConfig,
    pub iterations: usize,
    pub seconds: f64,
    pub seconds_per_iter: f64,
    pub notes: Vec<String>,
    /// Per training camera: the exponent its prior was raised to before the affine fit
    /// (`init_exponent`; absent when off, and in files written before session 34).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub init_exponents: BTreeMap<String, f64>,
    pub init: Option<GtMetrics>,
    pub aligned: Option<GtMetrics>,
    /// The direct alignment metrics without ground truth, for the affine init and the result.
    pub consistency_init: Consistency,
    pub consistency_aligned: Consistency,
    /// Per training camera, by the aligned depth: the share of its pixels no other training
    /// camera confirms (sees at a depth within 5 %), and of those outside every other camera's image (`uf_metrics::coverage`;
    /// absent in files written before session 35).
    #[serde(default)]
    pub coverage: BTreeMap<String, CoverageShare>,
    /// L_match's correspondences against ground truth (synth scenes; absent in files written
    /// before session 12).
    #[serde(default)]
    pub matches_gt: Option<uf_metrics::matches::MatchCheck>,
    pub final_loss: Option<crate::optimize::LogRow>,
    pub loss_curve: Vec<crate::optimize::LogRow>,
}

/// The metrics `write_outputs` wrote, for the caller to print.
pub struct Written {
    pub gt_init: Option<GtMetrics>,
    pub gt_aligned: Option<GtMetrics>,
    pub consistency_init: Consistency,
    pub consistency_aligned: Consistency,
    pub coverage: BTreeMap<String, CoverageShare>,
    pub matches_gt: Option<uf_metrics::matches::MatchCheck>,
}

/// Writes depth/, confidence/, init/ (affine initialisation), points/ and metrics.json.
pub fn write_outputs(scene: &Scene, p: &Problem, state: &State, out: &Path, preset: &str, seconds: f64) -> Result<Written, Error> {
    let res = state.results(p);
    let mut aligned: Vec<Vec<f32>> = res.iter().map(|(d, _)| to_scene_units(p, d)).collect();
    let init: Vec<Vec<f32>> = p.charts.iter().map(|c| to_scene_units(p, &c.d0)).collect();
    let t = p.frames;
    let images = view_images(scene, p)?;
    if p.cfg.temporal_median_frames > 0 {
        aligned = temporal_median(p, &images, &aligned);
    }
    let dir = uf_io::layout::AlignDir::new(out);
    for (ci, c) in p.charts.iter().enumerate() {
        let cam = &p.cams[c.view];
        let (w, h) = (cam.width, cam.height);
        arrays::write_f32_2d(&dir.depth(&cam.name, c.frame), &arrays::from_vec(h, w, aligned[ci].clone()))?;
        arrays::write_f32_2d(&dir.confidence(&cam.name, c.frame), &arrays::from_vec(h, w, res[ci].1.clone()))?;
        // The affine initialisation, for reports and comparisons (docs/INTERFACES.md).
        arrays::write_f32_2d(&dir.init(&cam.name, c.frame), &arrays::from_vec(h, w, init[ci].clone()))?;
    }
    for f in 0..t {
        let mut pc = PointCloud::default();
        for v in 0..p.views.len() {
            let cam = &p.cams[v];
            let img = &images[v][f];
            let d = &aligned[v * t + f];
            for (i, &z) in d.iter().enumerate() {
                let q = cam.unproject_pixel(i % cam.width, i / cam.width, z as f64);
                pc.positions.push([q.x as f32, q.y as f32, q.z as f32]);
                let c = img.get(i % cam.width, i / cam.width);
                pc.colors.push(c.map(|v| (v * 255.0).round() as u8));
            }
        }
        pc.write(&dir.points(f))?;
    }
    let gt = GroundTruth::read(scene, p)?;
    let gi = gt.as_ref().map(|g| gt_metrics_of(p, g, &init));
    let ga = gt.as_ref().map(|g| gt_metrics_of(p, g, &aligned));
    let ci = consistency_metrics(p, &images, &init);
    let ca = consistency_metrics(p, &images, &aligned);
    let mg = gt.as_ref().and_then(|g| crate::match_check::check(p, &g.depth));
    let cov = coverage_of(p, &aligned);
    let m = AlignMetrics {
        preset: preset.to_string(),
        config: p.cfg.clone(),
        iterations: state.iter,
        seconds,
        seconds_per_iter: seconds / state.iter.max(1) as f64,
        notes: p.notes.clone(),
        init_exponents: if p.cfg.init_exponent > 0.0 {
            p.cams.iter().zip(&p.exponents).map(|(c, &e)| (c.name.clone(), e)).collect()
        } else {
            BTreeMap::new()
        },
        init: gi.clone(),
        aligned: ga.clone(),
        consistency_init: ci.clone(),
        consistency_aligned: ca.clone(),
        coverage: cov.clone(),
        matches_gt: mg.clone(),
        final_loss: state.curve.last().cloned(),
        loss_curve: state.curve.clone(),
    };
    uf_io::atomic::write_json(&dir.metrics(), &m)?;
    Ok(Written { gt_init: gi, gt_aligned: ga, consistency_init: ci, consistency_aligned: ca, coverage: cov, matches_gt: mg })
}
