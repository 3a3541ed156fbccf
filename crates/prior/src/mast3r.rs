//! The reference the public UniFusion pipeline uses: MASt3R-SfM dense point maps with
//! confidence (`uf_io::import::mast3r`), brought into the scene's world and written as the
//! scene's reference. Each run has its own world (MASt3R's, or the calibrated one when it was
//! run with the calibrated poses, as UniFusion does); the similarity that maps its cameras onto
//! the scene's is estimated from the matched cameras (rotation from their orientations, then
//! scale and offset from their centres by least squares, as the public code aligns camera
//! locations) and refused when the cameras do not fit it.

use crate::reference::{maps_from_own_views, points_table, write};
use glam::{DMat3, DQuat, DVec3};
use std::path::Path;
use uf_io::import::mast3r::{self, Run};
use uf_io::{Error, Result, Scene};

/// MAtCha keeps MASt3R points above this confidence as its SfM points
/// (`sfm_confidence_threshold`); MASt3R's confidences are >= 1.
pub const MIN_CONF: f32 = 3.0;
/// A run whose cameras miss the scene's by more than this share of the scene extent (centres,
/// after the best similarity) or this many degrees (orientations) is refused.
const MAX_CENTRE_RESIDUAL: f64 = 0.05;
const MAX_ANGLE_DEG: f64 = 5.0;

/// x_scene = scale * rotation * x_run + offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub rotation: DQuat,
    pub scale: f64,
    pub offset: DVec3,
}

impl Similarity {
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.offset
    }
}

/// What `prepare --reference <MASt3R dir>` reports (reference/prepare.json).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Mast3rSummary {
    pub method: String,
    pub runs: usize,
    /// Images of the runs matched to training cameras, and those left out (no such camera).
    pub views_matched: usize,
    pub views_unmatched: Vec<String>,
    pub points_kept: usize,
    pub points_below_confidence: usize,
    /// Per run: the similarity's scale, and the cameras' residuals after it (centre, relative
    /// to the scene extent; orientation, degrees).
    pub scales: Vec<f64>,
    pub max_centre_residual: f64,
    pub max_angle_deg: f64,
}

/// The training camera an image stem names: the camera's name itself, or `<name>_<digits>`
/// (the public multi-frame script's naming).
fn camera_of(scene: &Scene, train: &[usize], stem: &str) -> Option<usize> {
    let named = |n: &str| train.iter().position(|&c| scene.cameras[c].name == n);
    named(stem).or_else(|| named(frame_suffix_prefix(stem)?))
}

/// `name` of `name_<digits>`.
fn frame_suffix_prefix(stem: &str) -> Option<&str> {
    let (prefix, digits) = stem.rsplit_once('_')?;
    (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())).then_some(prefix)
}

/// The similarity taking the run's camera poses `(run, scene)` (camera-to-world rotation and
/// centre) onto the scene's, and the worst residuals (centre distance, angle in degrees).
pub fn fit_similarity(pairs: &[((DMat3, DVec3), (DMat3, DVec3))]) -> Option<(Similarity, f64, f64)> {
    if pairs.len() < 2 {
        return None;
    }
    // Orientation: the mean of R_scene R_run^T over the cameras (quaternions on one hemisphere).
    let qs: Vec<DQuat> = pairs.iter().map(|((rr, _), (rs, _))| DQuat::from_mat3(&(*rs * rr.transpose()))).collect();
    let sum = qs.iter().fold(glam::DVec4::ZERO, |acc, q| {
        let v = glam::DVec4::from(*q);
        acc + if v.dot(glam::DVec4::from(qs[0])) < 0.0 { -v } else { v }
    });
    let rotation = DQuat::from_vec4(sum).normalize();
    // Scale and offset: least squares on the rotated centres.
    let xs: Vec<DVec3> = pairs.iter().map(|((_, c), _)| rotation * *c).collect();
    let ys: Vec<DVec3> = pairs.iter().map(|(_, (_, c))| *c).collect();
    let n = pairs.len() as f64;
    let (xm, ym) = (xs.iter().sum::<DVec3>() / n, ys.iter().sum::<DVec3>() / n);
    let sxx: f64 = xs.iter().map(|x| (*x - xm).length_squared()).sum();
    if sxx <= 1e-12 * ym.length_squared().max(1.0) {
        return None;
    }
    let scale = xs.iter().zip(&ys).map(|(x, y)| (*x - xm).dot(*y - ym)).sum::<f64>() / sxx;
    if scale <= 0.0 || !scale.is_finite() {
        return None;
    }
    let sim = Similarity { rotation, scale, offset: ym - scale * xm };
    let centre = xs.iter().zip(&ys).map(|(x, y)| (scale * *x + sim.offset - *y).length()).fold(0.0, f64::max);
    let angle = qs.iter().map(|q| q.angle_between(rotation).to_degrees()).fold(0.0, f64::max);
    Some((sim, centre, angle))
}

/// Reads the MASt3R-SfM output in `dir`, aligns every run to the scene and writes its points
/// above `min_conf` as the reference (confidence 1 - 1 / c, so MASt3R's c = 1 is 0 and large c
/// tend to 1; per frame for per-frame runs, every frame for a static one).
pub fn reference(scene: &Scene, train: &[usize], dir: &Path, min_conf: f32) -> Result<Mast3rSummary> {
    let runs = mast3r::read(dir, scene.frames())?;
    let (extent, _) = uf_geom::scene_extent(&train.iter().map(|&c| scene.cameras[c].clone()).collect::<Vec<_>>());
    let mut s = Mast3rSummary {
        method: format!("MASt3R-SfM point maps, confidence >= {min_conf}"),
        runs: runs.len(),
        views_matched: 0,
        views_unmatched: Vec::new(),
        points_kept: 0,
        points_below_confidence: 0,
        scales: Vec::new(),
        max_centre_residual: 0.0,
        max_angle_deg: 0.0,
    };
    // Each point goes to the view whose point map holds it (as MAtCha pairs a chart with its
    // own image's points): a dense map's pixel is visible there by construction.
    let mut obs = Vec::new();
    for run in &runs {
        let (sim, matched) = align_run(scene, train, run, extent, &mut s)?;
        for &(vi, k) in &matched {
            let v = &run.views[vi];
            for (p, &c) in v.points.iter().zip(&v.conf) {
                if c < min_conf {
                    s.points_below_confidence += 1;
                    continue;
                }
                let pos = sim.apply(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                obs.push((k, run.frame, pos, (1.0 - 1.0 / c).clamp(0.0, 1.0)));
            }
        }
    }
    if obs.is_empty() {
        return Err(Error::new(dir, format!("no MASt3R point of a training camera has confidence >= {min_conf}")));
    }
    s.points_kept = obs.len();
    let maps = maps_from_own_views(scene, train, &obs);
    let (pos, conf): (Vec<DVec3>, Vec<f32>) = obs.iter().map(|o| (o.2, o.3)).unzip();
    let frames: Option<Vec<usize>> = obs.iter().map(|o| o.1).collect();
    write(scene, train, &maps, Some(&points_table(&pos, conf, frames.as_deref())))?;
    uf_io::atomic::write_json(&scene.layout.reference_summary(), &s)?;
    Ok(s)
}

/// The similarity of one run, checked against the scene's cameras, and the run's views that
/// name a training camera as (view index in the run, index into `train`); records it in `s`.
fn align_run(scene: &Scene, train: &[usize], run: &Run, extent: f64, s: &mut Mast3rSummary) -> Result<(Similarity, Vec<(usize, usize)>)> {
    let mut pairs = Vec::new();
    let mut matched = Vec::new();
    for (vi, v) in run.views.iter().enumerate() {
        match camera_of(scene, train, &v.stem) {
            Some(k) => {
                let cam = &scene.cameras[train[k]];
                let m = v.cam_to_world;
                pairs.push(((DMat3::from_mat4(m), m.w_axis.truncate()), (cam.rotation(), cam.center())));
                matched.push((vi, k));
            }
            None => s.views_unmatched.push(v.stem.clone()),
        }
    }
    s.views_matched += pairs.len();
    let where_ = run.dir.join("cameras.json");
    let Some((sim, centre, angle)) = fit_similarity(&pairs) else {
        return Err(Error::new(
            &where_,
            format!(
                "{} of its images name training cameras; at least 2 with distinct centres are needed to place it in the scene",
                pairs.len()
            ),
        ));
    };
    let rel = centre / extent;
    if rel > MAX_CENTRE_RESIDUAL || angle > MAX_ANGLE_DEG {
        return Err(Error::new(
            &where_,
            format!(
                "its cameras do not match the scene's: after the best similarity a centre is off by {:.1} % of the extent and an orientation by {angle:.1} degrees",
                100.0 * rel
            ),
        ));
    }
    s.scales.push(sim.scale);
    s.max_centre_residual = s.max_centre_residual.max(rel);
    s.max_angle_deg = s.max_angle_deg.max(angle);
    Ok((sim, matched))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_similarity_of_known_cameras_is_recovered_and_one_camera_is_too_few() {
        let truth = Similarity {
            rotation: DQuat::from_axis_angle(DVec3::new(1.0, -2.0, 0.5).normalize(), 2.5),
            scale: 3.1,
            offset: DVec3::new(-1.0, 4.0, 2.0),
        };
        let r_truth = DMat3::from_quat(truth.rotation);
        let pairs: Vec<_> = (0..4)
            .map(|k| {
                let a = k as f64 * 1.7;
                let (rr, c) =
                    (DMat3::from_rotation_z(a) * DMat3::from_rotation_x(0.3 * k as f64), DVec3::new(a.cos(), a.sin(), 0.2 * k as f64));
                ((rr, c), (r_truth * rr, truth.apply(c)))
            })
            .collect();
        let (sim, centre, angle) = fit_similarity(&pairs).expect("four cameras");
        assert!((sim.scale - truth.scale).abs() < 1e-12 && (sim.offset - truth.offset).length() < 1e-12, "{sim:?}");
        assert!(sim.rotation.angle_between(truth.rotation) < 1e-9 && centre < 1e-12 && angle < 1e-6);
        assert!(fit_similarity(&pairs[..1]).is_none());
        // Cameras at one point fix no scale.
        let same: Vec<_> = pairs.iter().map(|&((r, _), (rs, _))| ((r, DVec3::ONE), (rs, DVec3::ZERO))).collect();
        assert!(fit_similarity(&same).is_none());
    }

    #[test]
    fn image_stems_name_cameras_directly_or_with_a_frame_suffix() {
        assert_eq!(frame_suffix_prefix("cam_2_00012"), Some("cam_2"));
        assert_eq!(frame_suffix_prefix("cam_2"), Some("cam"));
        assert_eq!(frame_suffix_prefix("cam_x"), None);
        assert_eq!(frame_suffix_prefix("cam"), None);
    }
}
