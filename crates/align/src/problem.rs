//! Everything Stage 1 precomputes from a scene: the normalised training cameras and their
//! rays, per-(view, frame) charts (reference depth and weights, affine-initialised depth D0,
//! quantile coordinates of D0), and the cross-view correspondences of L_match.

use crate::config::AlignConfig;
use crate::init::{apply_affine, fit_affine, power, quantile_coord, quantiles, response_exponent, samples, splat_points, Affine};
use crate::losses::matching::{build, Matches};
use crate::losses::ViewGeom;
use rayon::prelude::*;
use uf_geom::{Camera, Normalization};
use uf_io::{Error, Scene};

/// One (view, frame) depth map to align.
#[derive(Clone, Debug)]
pub struct Chart {
    pub view: usize,
    pub frame: usize,
    /// Affine-initialised depth (normalised units).
    pub d0: Vec<f64>,
    /// Reference depth (normalised units, 0 = none).
    pub dref: Vec<f64>,
    /// L_fit's per-pixel weights (`fit_weights`: the reference confidence, times the init
    /// agreement weight when `fit_init_cauchy` > 0).
    pub wfit: Vec<f64>,
    /// Quantile coordinate of D0 for the depth encoding.
    pub zq: Vec<f32>,
    pub affine: Affine,
    /// Set when this chart's fit was borrowed from another frame.
    pub fallback: Option<String>,
}

pub struct Problem {
    pub cfg: AlignConfig,
    /// Scene camera index of each training view.
    pub scene_views: Vec<usize>,
    /// Original (un-normalised) cameras of the training views.
    pub cams: Vec<Camera>,
    pub norm: Normalization,
    pub views: Vec<ViewGeom>,
    pub frames: usize,
    /// charts[view * frames + frame].
    pub charts: Vec<Chart>,
    /// Per view: normalised pixel coordinates (n x 2) and 1 / |ray|.
    pub uv: Vec<Vec<f32>>,
    pub inv_rnorm: Vec<Vec<f64>>,
    /// Per frame: correspondences between all ordered view pairs.
    pub matches: Vec<Vec<Matches>>,
    pub notes: Vec<String>,
    /// Per view: the exponent its prior was raised to (`init_exponent`; 1 when off).
    pub exponents: Vec<f64>,
}

/// Why no frame of a camera gave an affine fit, naming the file at fault: a prior that is
/// nowhere positive, a reference with no usable pixel (or reference points that miss the
/// camera), too few of them, or a prior whose trend runs against the reference.
fn no_fit_error(scene: &Scene, cam: &Camera, pre: &[PreChart]) -> Error {
    let name = &cam.name;
    if pre.iter().all(|(mono, ..)| !mono.iter().any(|&v| v > 0.0)) {
        return Error::new(scene.layout.mono(name, 0), format!("camera '{name}': the monocular prior is nowhere positive in any frame"));
    }
    let usable = |(_, d, w, _): &PreChart| d.iter().zip(w).filter(|(&d, &w)| d > crate::init::MIN_DEPTH && w > 0.0).count();
    let most = pre.iter().map(usable).max().unwrap_or(0);
    let refp = scene.layout.reference(name, 0);
    let (file, source) = if refp.exists() {
        (refp, "its reference depth")
    } else if let Some(rel) = scene.reference_points_rel() {
        (scene.layout.reference_points(&rel), "the scene's reference points")
    } else {
        (scene.root().join("scene.json"), "the scene's reference geometry")
    };
    let msg = match most {
        0 => format!(
            "camera '{name}': {source} gives no usable pixel in any frame (zero depth, zero confidence or nothing projects into it)"
        ),
        n if n < 10 => {
            format!("camera '{name}': {source} gives at most {n} usable pixels per frame, fewer than the 10 an affine fit needs")
        }
        _ => format!("camera '{name}': no positive affine fit of the prior to {source} in any frame (is mono_kind right?)"),
    };
    Error::new(file, msg)
}

/// One chart's prior (filtered), reference depth and weights, and affine fit.
type PreChart = (Vec<f32>, Vec<f64>, Vec<f64>, Option<Affine>);

/// `init_exponent`: per view, the prior's response exponent from all its frames' reference
/// samples (`init::response_exponent`); each chart's prior is raised to it and refitted.
/// Returns the exponent of each view.
fn response_exponents(pre: &mut [PreChart], frames: usize, kind: uf_io::MonoKind, cfg: &AlignConfig) -> Vec<f64> {
    pre.par_chunks_mut(frames)
        .map(|charts| {
            let s: Vec<_> = charts.iter().filter_map(|(mono, dref, wref, _)| samples(mono, kind, dref, wref)).collect();
            let p = response_exponent(&s, cfg.init_rma, cfg.init_exponent);
            if p != 1.0 {
                for (mono, dref, wref, fit) in charts.iter_mut() {
                    *mono = power(mono, p);
                    *fit = fit_affine(mono, kind, dref, wref, cfg.init_rma);
                }
            }
            p
        })
        .collect()
}

impl Problem {
    pub fn chart(&self, view: usize, frame: usize) -> &Chart {
        &self.charts[view * self.frames + frame]
    }

    pub fn extent(&self) -> f64 {
        self.cfg.target_extent
    }

    /// Builds the problem; errors name the file or camera at fault.
    pub fn new(scene: &Scene, cfg: &AlignConfig) -> Result<Problem, Error> {
        scene.require_mono()?;
        let scene_views = scene.train_indices();
        let cams: Vec<Camera> = scene_views.iter().map(|&i| scene.cameras[i].clone()).collect();
        let norm = Normalization::fit(&cams, cfg.target_extent);
        let views: Vec<ViewGeom> = cams.iter().map(|c| ViewGeom::new(&norm.apply_camera(c))).collect();
        let frames = scene.frames();
        let max_depth = 20.0 * cfg.target_extent;
        let sparse: Option<Vec<[f64; 3]>> = scene.reference_points()?.map(|pc| {
            pc.positions.iter().map(|p| norm.apply_point(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).to_array()).collect()
        });
        let jobs: Vec<(usize, usize)> = (0..views.len()).flat_map(|v| (0..frames).map(move |f| (v, f))).collect();
        // Reference and fit per chart (in parallel; files are read here).
        let pre: Vec<Result<(Vec<f32>, Vec<f64>, Vec<f64>, Option<Affine>), Error>> = jobs
            .par_iter()
            .map(|&(v, f)| {
                let sc = scene_views[v];
                let mono = scene.mono(sc, f)?;
                let mut mono: Vec<f32> = mono.iter().copied().collect();
                if cfg.prior_median_radius > 0 {
                    let (w, h) = (scene.cameras[sc].width, scene.cameras[sc].height);
                    let rgb = scene.image(sc, f)?;
                    mono = crate::prior_median::filter(&mono, &rgb.data, w, h, cfg.prior_median_radius, cfg.prior_median_colour);
                }
                let (dref, wref) = match scene.reference(sc, f)? {
                    Some(r) => (
                        r.depth.iter().map(|&z| if z > 0.0 { norm.apply_depth(z as f64) } else { 0.0 }).collect::<Vec<f64>>(),
                        r.conf.iter().map(|&c| c as f64).collect::<Vec<f64>>(),
                    ),
                    None => match &sparse {
                        Some(pts) => {
                            let d = splat_points(&views[v].cam, pts);
                            let w = d.iter().map(|&z| if z > 0.0 { 1.0 } else { 0.0 }).collect();
                            (d, w)
                        }
                        None => (vec![0.0; mono.len()], vec![0.0; mono.len()]),
                    },
                };
                let fit = fit_affine(&mono, scene.mono_kind(), &dref, &wref, cfg.init_rma);
                Ok((mono, dref, wref, fit))
            })
            .collect();
        let mut pre: Vec<_> = pre.into_iter().collect::<Result<_, _>>()?;
        let mut notes = Vec::new();
        let exponents =
            if cfg.init_exponent > 0.0 { response_exponents(&mut pre, frames, scene.mono_kind(), cfg) } else { vec![1.0; views.len()] };
        let mut charts = Vec::with_capacity(jobs.len());
        for (&(v, f), (mono, dref, wref, fit)) in jobs.iter().zip(&pre) {
            // Fallback: a frame without usable reference borrows the nearest frame's fit.
            let (affine, fallback) = match fit {
                Some(a) => (*a, None),
                None => {
                    let near = (0..frames)
                        .filter_map(|g| pre[v * frames + g].3.map(|a| (g.abs_diff(f), g, a)))
                        .min_by_key(|x| (x.0, x.1))
                        .ok_or_else(|| no_fit_error(scene, &scene.cameras[scene_views[v]], &pre[v * frames..(v + 1) * frames]))?;
                    let msg = format!("camera '{}' frame {f}: no usable reference, using the affine fit of frame {}", cams[v].name, near.1);
                    notes.push(msg.clone());
                    (near.2, Some(msg))
                }
            };
            let mut d0 = apply_affine(mono, scene.mono_kind(), &affine, max_depth);
            let (w, h) = (views[v].cam.width, views[v].cam.height);
            if crate::init_smooth::correct(&mut d0, dref, wref, w, h, cfg.init_smooth, cfg.init_smooth_ridge) {
                d0.iter_mut().for_each(|z| *z = z.clamp(crate::init::MIN_DEPTH, max_depth));
            }
            let wfit = fit_weights(cfg, dref, wref, &d0);
            charts.push(Chart { view: v, frame: f, d0, dref: dref.clone(), wfit, zq: Vec::new(), affine, fallback });
        }
        // Depth-encoding coordinates from the quantiles of each view's D0 over all frames.
        for v in 0..views.len() {
            let all: Vec<f64> = (0..frames).flat_map(|f| charts[v * frames + f].d0.iter().copied()).collect();
            let q = quantiles(&all, cfg.depth_bins);
            for f in 0..frames {
                let c = &mut charts[v * frames + f];
                c.zq = c.d0.iter().map(|&d| quantile_coord(&q, d) as f32).collect();
            }
        }
        let uv: Vec<Vec<f32>> = views
            .iter()
            .map(|g| {
                let (w, h) = (g.cam.width, g.cam.height);
                (0..w * h).flat_map(|i| [((i % w) as f32 + 0.5) / w as f32, ((i / w) as f32 + 0.5) / h as f32]).collect()
            })
            .collect();
        let inv_rnorm = views.iter().map(|g| g.rays.iter().map(|r| 1.0 / r.length()).collect()).collect();
        let tol = cfg.match_tol * cfg.target_extent;
        let nv = views.len();
        let matches: Vec<Vec<Matches>> = (0..frames)
            .into_par_iter()
            .map(|f| {
                let mut sets = Vec::new();
                for i in 0..nv {
                    for j in 0..nv {
                        if i != j {
                            let pix = build(
                                &views[i],
                                &views[j],
                                &charts[i * frames + f].dref,
                                &charts[j * frames + f].dref,
                                tol,
                                cfg.max_matches,
                            );
                            sets.push(Matches { i, j, pix });
                        }
                    }
                }
                sets
            })
            .collect();
        for v in 0..nv {
            let n: usize = matches.iter().flatten().filter(|m| m.i == v || m.j == v).map(|m| m.pix.len()).sum();
            if n == 0 {
                notes.push(format!(
                    "camera '{}' has no correspondences with any other camera (no overlap in the reference geometry); L_match ignores it",
                    cams[v].name
                ));
            }
        }
        Ok(Problem { cfg: cfg.clone(), scene_views, cams, norm, views, frames, charts, uv, inv_rnorm, matches, notes, exponents })
    }
}

/// L_fit's per-pixel weights of a chart: the reference confidence (or 1 wherever there is a
/// reference depth, `fit_use_ref_conf = false`), times the Cauchy weight of the reference's
/// log residual to the initial depth `d0` when `fit_init_cauchy` > 0.
pub fn fit_weights(cfg: &AlignConfig, dref: &[f64], wref: &[f64], d0: &[f64]) -> Vec<f64> {
    let s = cfg.fit_init_cauchy;
    (0..dref.len())
        .map(|i| {
            if dref[i] <= 0.0 {
                return 0.0;
            }
            let w = if cfg.fit_use_ref_conf { wref[i] } else { 1.0 };
            if s > 0.0 && d0[i] > 0.0 {
                let r = (dref[i] / d0[i]).ln() / s;
                w / (1.0 + r * r)
            } else {
                w
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_weights_keep_the_points_that_agree_with_the_init_and_drop_outliers() {
        let dref = [0.0, 2.0, 2.0, 2.0];
        let wref = [0.0, 0.5, 1.0, 1.0];
        let d0 = [2.0, 2.0, 2.0 * 1.03f64.recip(), 2.5];
        let off = AlignConfig { fit_init_cauchy: 0.0, ..AlignConfig::default() };
        assert_eq!(fit_weights(&off, &dref, &wref, &d0), vec![0.0, 0.5, 1.0, 1.0]);
        let no_conf = AlignConfig { fit_use_ref_conf: false, ..off };
        assert_eq!(fit_weights(&no_conf, &dref, &wref, &d0), vec![0.0, 1.0, 1.0, 1.0]);
        let on = AlignConfig { fit_init_cauchy: 0.03, ..AlignConfig::default() };
        let w = fit_weights(&on, &dref, &wref, &d0);
        // Exact agreement keeps the reference weight; a residual of ln(1.03) ~ one Cauchy
        // scale halves it (1 / (1 + 0.985^2) = 0.507); a 25 % outlier keeps ~2 % of it
        // (1 / (1 + (ln 1.25 / 0.03)^2) = 0.0178).
        assert_eq!(w[0], 0.0);
        assert!((w[1] - 0.5).abs() < 1e-12);
        let half = 1.0 / (1.0 + (1.03f64.ln() / 0.03).powi(2));
        assert!((w[2] - half).abs() < 1e-12 && (w[2] - 0.507).abs() < 1e-3);
        assert!((w[3] - 1.0 / (1.0 + (0.8f64.ln() / 0.03).powi(2))).abs() < 1e-12 && (w[3] - 0.0178).abs() < 1e-4);
    }
}
