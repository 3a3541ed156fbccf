//! Ground truth scores (near) perfectly on the alignment metrics: the metric floor.

use uf_align::{outputs::gt_metrics, AlignConfig, Problem};

/// A tiny synth scene (its folder, the scene, the `fast` problem, ground-truth depth per chart).
fn tiny_scene(seed: u64) -> (tempfile::TempDir, uf_io::Scene, Problem, Vec<Vec<f32>>) {
    let d = tempfile::tempdir().unwrap();
    let mut cfg = uf_synth::SynthConfig::preset("tiny").unwrap();
    cfg.seed = seed;
    uf_synth::generate(&cfg, d.path(), &|| {}).unwrap();
    let scene = uf_io::Scene::open(d.path()).unwrap();
    let p = Problem::new(&scene, &AlignConfig::preset("fast").unwrap()).unwrap();
    let gts: Vec<Vec<f32>> =
        p.charts.iter().map(|c| scene.gt_depth(p.scene_views[c.view], c.frame).unwrap().unwrap().iter().copied().collect()).collect();
    (d, scene, p, gts)
}

#[test]
fn ground_truth_depth_has_near_zero_alignment_errors() {
    let (_d, scene, p, gts) = tiny_scene(1);
    let m = gt_metrics(&scene, &p, &gts).unwrap().unwrap();
    eprintln!("GT metrics: {m:?}");
    assert!(m.abs_rel < 1e-9 && m.delta1 == 1.0);
    assert!(m.order_violation < 0.02, "GT order violation floor {}", m.order_violation);
    assert!(m.reprojection_px < 0.3, "GT reprojection {}", m.reprojection_px);
    assert!(m.flicker < 1e-6 && m.flow_warped < 1e-3, "{m:?}");
    // The affine initialisation is clearly worse than the truth on every metric.
    let init: Vec<Vec<f32>> = p.charts.iter().map(|c| uf_align::outputs::to_scene_units(&p, &c.d0)).collect();
    let mi = gt_metrics(&scene, &p, &init).unwrap().unwrap();
    eprintln!("init metrics: {mi:?}");
    assert!(mi.abs_rel > 0.02 && mi.order_violation > m.order_violation && mi.reprojection_px > m.reprojection_px);
    // The metrics without ground truth: (near) zero on the truth, which they never saw, and
    // clearly worse on the affine initialisation.
    let images = uf_align::outputs::view_images(&scene, &p).unwrap();
    let c = uf_align::outputs::consistency_metrics(&p, &images, &gts);
    let ci = uf_align::outputs::consistency_metrics(&p, &images, &init);
    eprintln!("GT-free on GT: {c:?}\nGT-free on init: {ci:?}");
    assert!(c.cross_view_pixels > 1000 && c.temporal_pixels > 1000, "{c:?}");
    assert!(c.cross_view_abs_rel < 0.01 && c.cross_view_agree > 0.95 && c.reprojection_px < 0.3, "{c:?}");
    assert!(c.temporal_abs_rel < 1e-3 && c.order_violation < 0.02, "{c:?}");
    assert!(ci.cross_view_abs_rel > 3.0 * c.cross_view_abs_rel && ci.temporal_abs_rel > 3.0 * c.temporal_abs_rel.max(1e-3));
    assert!(ci.order_violation > c.order_violation && ci.reprojection_px > c.reprojection_px);
}

#[test]
fn covisible_and_single_view_absrel_split_the_pixels_by_what_other_cameras_see() {
    let (_d, scene, p, gts) = tiny_scene(2);
    // Scale the depth by 1.2 exactly where no other training camera sees the pixel.
    let (nv, t) = (p.views.len(), p.frames);
    let mut scaled = gts.clone();
    for f in 0..t {
        let views: Vec<uf_metrics::View> = (0..nv).map(|v| uf_metrics::View { cam: &p.cams[v], depth: &gts[v * t + f] }).collect();
        for a in 0..nv {
            let mut seen = vec![false; gts[a * t + f].len()];
            for b in (0..nv).filter(|&b| b != a) {
                uf_metrics::depth::covisible(&views[a], &views[b]).iter().for_each(|&(i, _)| seen[i] = true);
            }
            scaled[a * t + f].iter_mut().zip(&seen).filter(|(_, &s)| !s).for_each(|(z, _)| *z *= 1.2);
        }
    }
    let m = gt_metrics(&scene, &p, &scaled).unwrap().unwrap();
    assert!(m.covisible_share > 0.05 && m.covisible_share < 0.95, "{m:?}");
    assert!(m.abs_rel_covisible < 1e-9, "{m:?}");
    assert!((m.abs_rel_single_view - 0.2).abs() < 1e-6, "{m:?}");
    // The whole-image AbsRel is the pixel-weighted mean of the two.
    assert!((m.abs_rel - 0.2 * (1.0 - m.covisible_share)).abs() < 1e-6, "{m:?}");
}
