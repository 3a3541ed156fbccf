//! The pixel pairs L_match uses (built from the reference geometry,
//! `losses::matching::build`), checked against ground truth on synth scenes with
//! `uf_metrics::matches`. With a triangulated reference they come from image matching, so
//! this is how good the realistic path's matches are.

use crate::problem::Problem;
use glam::DVec2;
use uf_metrics::matches::{error_px, MatchCheck};

/// `gt_depth`: the ground-truth depth of every chart (`outputs::GroundTruth`). None when
/// Stage 1 built no matches.
pub fn check(p: &Problem, gt_depth: &[Vec<f32>]) -> Option<MatchCheck> {
    let t = p.frames;
    let mut errors = Vec::new();
    for (f, sets) in p.matches.iter().enumerate() {
        for m in sets {
            let (a, b) = (&p.cams[m.i], &p.cams[m.j]);
            for &(px, u, v) in &m.pix {
                let uv_a = DVec2::new((px % a.width) as f64 + 0.5, (px / a.width) as f64 + 0.5);
                errors.push(error_px(a, &gt_depth[m.i * t + f], uv_a, b, &gt_depth[m.j * t + f], DVec2::new(u, v)));
            }
        }
    }
    MatchCheck::from_errors(&errors)
}
