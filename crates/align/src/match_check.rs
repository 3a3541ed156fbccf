//! The pixel pairs L_match uses (built from the reference geometry,
//! `losses::matching::build`), checked against ground truth on synth scenes with
//! `uf_metrics::matches`. With a triangulated reference they come from image matching, so
//! this is how good the realistic path's matches are.

use crate::problem::Problem;
use glam::DVec2;
use uf_io::{Error, Scene};
use uf_metrics::matches::{error_px, MatchCheck};

/// None when the scene has no ground-truth depth or Stage 1 built no matches.
pub fn check(scene: &Scene, p: &Problem) -> Result<Option<MatchCheck>, Error> {
    let t = p.frames;
    let mut gt = Vec::with_capacity(p.views.len() * t);
    for &sv in &p.scene_views {
        for f in 0..t {
            match scene.gt_depth(sv, f)? {
                Some(g) => gt.push(g.iter().copied().collect::<Vec<f32>>()),
                None => return Ok(None),
            }
        }
    }
    let mut errors = Vec::new();
    for (f, sets) in p.matches.iter().enumerate() {
        for m in sets {
            let (a, b) = (&p.cams[m.i], &p.cams[m.j]);
            for &(px, u, v) in &m.pix {
                let uv_a = DVec2::new((px % a.width) as f64 + 0.5, (px / a.width) as f64 + 0.5);
                errors.push(error_px(a, &gt[m.i * t + f], uv_a, b, &gt[m.j * t + f], DVec2::new(u, v)));
            }
        }
    }
    Ok(MatchCheck::from_errors(&errors))
}
