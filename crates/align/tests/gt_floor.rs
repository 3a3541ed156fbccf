//! Ground truth scores (near) perfectly on the alignment metrics: the metric floor.

use uf_align::{outputs::gt_metrics, AlignConfig, Problem};

#[test]
fn ground_truth_depth_has_near_zero_alignment_errors() {
    let d = tempfile::tempdir().unwrap();
    let mut cfg = uf_synth::SynthConfig::preset("tiny").unwrap();
    cfg.seed = 1;
    uf_synth::generate(&cfg, d.path(), &|| {}).unwrap();
    let scene = uf_io::Scene::open(d.path()).unwrap();
    let p = Problem::new(&scene, &AlignConfig::preset("fast").unwrap()).unwrap();
    let gts: Vec<Vec<f32>> =
        p.charts.iter().map(|c| scene.gt_depth(p.scene_views[c.view], c.frame).unwrap().unwrap().iter().copied().collect()).collect();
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
