//! Stage 1 end to end on a tiny synth scene: the total depth-map gradient of a batch against
//! finite differences, a short run that improves on the initialisation, determinism, and the
//! documented fallbacks for bad reference geometry.

use uf_align::optimize::batch_loss;
use uf_align::{AlignConfig, Problem, State};

fn scene(dir: &std::path::Path, seed: u64) -> uf_io::Scene {
    let mut cfg = uf_synth::SynthConfig::preset("tiny").unwrap();
    cfg.seed = seed;
    uf_synth::generate(&cfg, dir, &|| {}).unwrap();
    uf_io::Scene::open(dir).unwrap()
}

/// The tiny synth scene with one prior error family (`uf_synth::prior_errors`).
fn scene_with_prior_error(dir: &std::path::Path, family: &str) -> uf_io::Scene {
    let mut cfg = uf_synth::SynthConfig::preset("tiny").unwrap();
    cfg.prior_errors = vec![family.into()];
    uf_synth::generate(&cfg, dir, &|| {}).unwrap();
    uf_io::Scene::open(dir).unwrap()
}

#[test]
fn total_batch_gradient_matches_finite_differences() {
    let d = tempfile::tempdir().unwrap();
    let s = scene(d.path(), 2);
    let mut cfg = AlignConfig::preset("paper").unwrap();
    cfg.w_depth_grad = 0.3; // exercise every term
    let p = Problem::new(&s, &cfg).unwrap();
    let frames = [1usize, 3];
    let nv = p.views.len();
    // Perturbed depths so that every loss is active.
    let depths: Vec<Vec<f64>> = (0..frames.len() * nv)
        .map(|b| {
            p.chart(b % nv, frames[b / nv])
                .d0
                .iter()
                .enumerate()
                .map(|(i, &z)| z * (1.0 + 0.05 * ((i * 7919 + b) as f64 * 0.37).sin()))
                .collect()
        })
        .collect();
    let thetas: Vec<Vec<f64>> = depths.iter().map(|d| (0..d.len()).map(|i| (i as f64 * 0.1).cos()).collect()).collect();
    let (parts, gd, gt) = batch_loss(&p, &frames, &depths, &thetas);
    assert!(parts.fit > 0.0 && parts.structure > 0.0 && parts.matching > 0.0 && parts.order > 0.0 && parts.ssi > 0.0);
    let total = |ds: &[Vec<f64>], ts: &[Vec<f64>]| batch_loss(&p, &frames, ds, ts).0.total();
    let h = 1e-6;
    let mut checked = 0;
    for b in [0, 3, 5] {
        for i in (0..depths[b].len()).step_by(97) {
            let mut dp = depths.clone();
            dp[b][i] += h;
            let mut dm = depths.clone();
            dm[b][i] -= h;
            let fd = (total(&dp, &thetas) - total(&dm, &thetas)) / (2.0 * h);
            let err = (fd - gd[b][i]).abs() / fd.abs().max(gd[b][i].abs()).max(1e-5);
            // The L1 terms have kinks; a perturbation of 1e-6 crosses one only by accident.
            assert!(err < 1e-3, "chart {b} pixel {i}: analytic {} vs fd {fd}", gd[b][i]);
            checked += 1;
        }
        for i in (0..thetas[b].len()).step_by(131) {
            let mut tp = thetas.clone();
            tp[b][i] += h;
            let mut tm = thetas.clone();
            tm[b][i] -= h;
            let fd = (total(&depths, &tp) - total(&depths, &tm)) / (2.0 * h);
            assert!((fd - gt[b][i]).abs() < 1e-6 + 1e-4 * fd.abs(), "theta {b} {i}");
        }
    }
    assert!(checked > 50);
}

fn run(s: &uf_io::Scene, iters: usize, threads: usize) -> Vec<Vec<f64>> {
    let mut cfg = AlignConfig::preset("fast").unwrap();
    cfg.iterations = iters;
    let p = Problem::new(s, &cfg).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let mut st = State::new(&p);
        st.run(&p, &mut |_, _| {}, &mut |_| {}).unwrap();
        st.results(&p).into_iter().map(|r| r.0).collect()
    })
}

#[test]
fn short_run_improves_and_is_deterministic_for_any_thread_count() {
    let d = tempfile::tempdir().unwrap();
    let s = scene(d.path(), 3);
    let a = run(&s, 150, 1);
    let b = run(&s, 150, 2);
    assert_eq!(a, b, "results depend on the thread count");
    let p = Problem::new(&s, &AlignConfig::preset("fast").unwrap()).unwrap();
    let to = |v: &Vec<f64>| uf_align::outputs::to_scene_units(&p, v);
    let init: Vec<Vec<f32>> = p.charts.iter().map(|c| to(&c.d0)).collect();
    let al: Vec<Vec<f32>> = a.iter().map(to).collect();
    let mi = uf_align::outputs::gt_metrics(&s, &p, &init).unwrap().unwrap();
    let ma = uf_align::outputs::gt_metrics(&s, &p, &al).unwrap().unwrap();
    eprintln!("init {mi:?}\naligned {ma:?}");
    assert!(ma.abs_rel < mi.abs_rel && ma.order_violation < mi.order_violation, "no improvement");
    // Where ground truth ranks the result above the init, so do the metrics without it.
    let images = uf_align::outputs::view_images(&s, &p).unwrap();
    let ci = uf_align::outputs::consistency_metrics(&p, &images, &init);
    let ca = uf_align::outputs::consistency_metrics(&p, &images, &al);
    eprintln!("GT-free init {ci:?}\nGT-free aligned {ca:?}");
    assert!(ca.cross_view_abs_rel < ci.cross_view_abs_rel && ca.order_violation < ci.order_violation, "GT-free ranking");
    assert!(al.iter().flatten().all(|v| v.is_finite() && *v > 0.0));
}

#[test]
fn bad_reference_geometry_falls_back_or_fails_clearly() {
    let d = tempfile::tempdir().unwrap();
    let s = scene(d.path(), 4);
    let zero = ndarray::Array2::<f32>::zeros((48, 64));
    // One frame of one camera without reference: borrows the nearest frame's fit.
    uf_io::arrays::write_f32_2d(&s.layout.reference("cam01", 2), &zero).unwrap();
    let s = uf_io::Scene::open(d.path()).unwrap();
    let p = Problem::new(&s, &AlignConfig::preset("fast").unwrap()).unwrap();
    let c = p.chart(1, 2);
    assert!(c.fallback.as_deref().unwrap().contains("frame 1") || c.fallback.as_deref().unwrap().contains("frame 3"), "{:?}", c.fallback);
    assert!(p.notes.iter().any(|n| n.contains("cam01")));
    assert!(c.d0.iter().all(|v| v.is_finite() && *v > 0.0));
    // A camera with no reference in any frame: a clear error naming it.
    for f in 0..s.frames() {
        uf_io::arrays::write_f32_2d(&s.layout.reference("cam02", f), &zero).unwrap();
    }
    let s = uf_io::Scene::open(d.path()).unwrap();
    let e = Problem::new(&s, &AlignConfig::preset("fast").unwrap()).err().unwrap().to_string();
    assert!(e.contains("cam02") && e.contains("reference"), "{e}");
}

#[test]
fn the_colour_guided_median_moves_a_bled_prior_toward_the_truth() {
    let d = tempfile::tempdir().unwrap();
    let s = scene_with_prior_error(d.path(), "bleed");
    let init_abs_rel = |radius: usize| {
        let p = Problem::new(&s, &AlignConfig { prior_median_radius: radius, ..AlignConfig::preset("fast").unwrap() }).unwrap();
        let init: Vec<Vec<f32>> = p.charts.iter().map(|c| uf_align::outputs::to_scene_units(&p, &c.d0)).collect();
        uf_align::outputs::gt_metrics(&s, &p, &init).unwrap().unwrap().abs_rel
    };
    let (off, on) = (init_abs_rel(0), init_abs_rel(3));
    eprintln!("init AbsRel on a bled prior: {off:.4} unfiltered, {on:.4} filtered");
    assert!(on < off, "{on} >= {off}");
}

#[test]
fn the_temporal_median_takes_a_moving_figures_per_frame_scale_out() {
    // The `dynamic` family gives the moving parts a prior scale of their own each frame; the
    // per-chart init keeps it. A fixed camera's pixel that keeps its colour between frames sees
    // the same surface, so the median over frames pulls the per-frame scale back.
    let d = tempfile::tempdir().unwrap();
    let s = scene_with_prior_error(d.path(), "dynamic");
    let p = Problem::new(&s, &AlignConfig::preset("fast").unwrap()).unwrap();
    assert_eq!(p.cfg.temporal_median_frames, 3);
    let init: Vec<Vec<f32>> = p.charts.iter().map(|c| uf_align::outputs::to_scene_units(&p, &c.d0)).collect();
    let images = uf_align::outputs::view_images(&s, &p).unwrap();
    let filtered = uf_align::outputs::temporal_median(&p, &images, &init);
    let m = |d: &[Vec<f32>]| uf_align::outputs::gt_metrics(&s, &p, d).unwrap().unwrap();
    let (before, after) = (m(&init), m(&filtered));
    eprintln!(
        "AbsRel moving parts {:.4} -> {:.4}, static {:.4} -> {:.4}",
        before.abs_rel_dynamic, after.abs_rel_dynamic, before.abs_rel_static, after.abs_rel_static
    );
    assert!(after.abs_rel_dynamic < before.abs_rel_dynamic && after.abs_rel < before.abs_rel);
    assert!(filtered.iter().flatten().all(|v| v.is_finite() && *v > 0.0));
    // Off, it is the identity.
    let off = Problem::new(&s, &AlignConfig { temporal_median_frames: 0, ..AlignConfig::preset("fast").unwrap() }).unwrap();
    assert_eq!(uf_align::outputs::temporal_median(&off, &images, &init), init);
}

#[test]
fn the_written_depth_is_the_temporal_median_of_the_fields_depth() {
    // `write_outputs` applies the preset's temporal median to what the fields give: depth/
    // holds `outputs::temporal_median` of `State::results`, not the raw maps.
    let d = tempfile::tempdir().unwrap();
    let s = scene_with_prior_error(d.path(), "dynamic");
    let mut cfg = AlignConfig::preset("fast").unwrap();
    cfg.iterations = 20;
    let p = Problem::new(&s, &cfg).unwrap();
    let mut st = State::new(&p);
    st.run(&p, &mut |_, _| {}, &mut |_| {}).unwrap();
    let raw: Vec<Vec<f32>> = st.results(&p).iter().map(|r| uf_align::outputs::to_scene_units(&p, &r.0)).collect();
    let out = d.path().join("align");
    uf_align::outputs::write_outputs(&s, &p, &st, &out, "fast", 0.0).unwrap();
    let images = uf_align::outputs::view_images(&s, &p).unwrap();
    let want = uf_align::outputs::temporal_median(&p, &images, &raw);
    assert_ne!(want, raw, "the filter changed nothing on a dynamic scene");
    let dir = uf_io::layout::AlignDir::new(&out);
    for (ci, c) in p.charts.iter().enumerate() {
        let cam = &p.cams[c.view];
        let got = uf_io::arrays::read_f32_2d(&dir.depth(&cam.name, c.frame), Some((cam.height, cam.width))).unwrap();
        assert_eq!(got.iter().copied().collect::<Vec<f32>>(), want[ci], "chart {ci}");
    }
}

#[test]
fn the_response_exponent_is_chosen_per_view_and_recorded() {
    // `init_exponent`: one exponent per view on the grid 1 +- 0.05 k within the range, the
    // charts refitted on the powered prior (finite, positive), and metrics.json naming each
    // camera's exponent; off, every view keeps 1 and metrics.json has no entry.
    let d = tempfile::tempdir().unwrap();
    let s = scene(d.path(), 0);
    let mut cfg = AlignConfig { init_exponent: 0.4, ..AlignConfig::preset("fast").unwrap() };
    cfg.iterations = 2;
    let p = Problem::new(&s, &cfg).unwrap();
    assert_eq!(p.exponents.len(), p.cams.len());
    for &e in &p.exponents {
        let k = (e - 1.0) / 0.05;
        assert!((0.6 - 1e-9..=1.4 + 1e-9).contains(&e) && (k - k.round()).abs() < 1e-9, "{e}");
    }
    assert!(p.charts.iter().all(|c| c.d0.iter().all(|z| z.is_finite() && *z > 0.0)));
    let mut st = State::new(&p);
    st.run(&p, &mut |_, _| {}, &mut |_| {}).unwrap();
    let out = d.path().join("align");
    uf_align::outputs::write_outputs(&s, &p, &st, &out, "fast", 0.0).unwrap();
    let m: uf_align::outputs::AlignMetrics = serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let want: std::collections::BTreeMap<String, f64> = p.cams.iter().map(|c| c.name.clone()).zip(p.exponents.iter().copied()).collect();
    assert_eq!(m.init_exponents, want);
    // Off: the prior as it is.
    let off = Problem::new(&s, &AlignConfig { init_exponent: 0.0, ..cfg.clone() }).unwrap();
    assert!(off.exponents.iter().all(|&e| e == 1.0));
    let mut st = State::new(&off);
    st.run(&off, &mut |_, _| {}, &mut |_| {}).unwrap();
    let out = d.path().join("align_off");
    uf_align::outputs::write_outputs(&s, &off, &st, &out, "fast", 0.0).unwrap();
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    assert!(!text.contains("init_exponents"));
}

#[test]
fn coverage_names_every_camera_and_follows_ground_truth() {
    // metrics.json's `coverage`: per training camera, the shares no other camera confirms by
    // the aligned depth, against the same measure on ground truth. Outside every other
    // camera's image: a point moved by a few percent of its depth crosses a frustum edge only
    // on a thin band of pixels (measured 0.012 here, AbsRel 0.044). Confirmation asks the two
    // views' depths to agree within 5 %, which two views' errors of ~4 % each miss on part of
    // the covisible ~45 %: measured up to 0.072 here; the bound allows a quarter of them.
    let d = tempfile::tempdir().unwrap();
    let s = scene(d.path(), 0);
    let mut cfg = AlignConfig::preset("fast").unwrap();
    cfg.iterations = 20;
    let p = Problem::new(&s, &cfg).unwrap();
    let mut st = State::new(&p);
    st.run(&p, &mut |_, _| {}, &mut |_| {}).unwrap();
    let out = d.path().join("align");
    uf_align::outputs::write_outputs(&s, &p, &st, &out, "fast", 0.0).unwrap();
    let m: uf_align::outputs::AlignMetrics = serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let names: Vec<&String> = m.coverage.keys().collect();
    let mut want: Vec<&String> = p.cams.iter().map(|c| &c.name).collect();
    want.sort();
    assert_eq!(names, want);
    let gt: Vec<Vec<f32>> =
        p.charts.iter().map(|c| s.gt_depth(p.scene_views[c.view], c.frame).unwrap().unwrap().iter().copied().collect()).collect();
    let by_gt = uf_align::outputs::coverage_of(&p, &gt);
    for (cam, c) in &m.coverage {
        assert!((0.0..=1.0).contains(&c.single_view_share) && c.outside_share <= c.single_view_share, "{cam}: {c:?}");
        let g = by_gt[cam];
        assert!(g.single_view_share > 0.05, "{cam}: the tiny scene's cameras each see something alone ({g:?})");
        assert!((c.outside_share - g.outside_share).abs() < 0.02, "{cam}: {c:?} against ground truth {g:?}");
        assert!((c.single_view_share - g.single_view_share).abs() < 0.1, "{cam}: {c:?} against ground truth {g:?}");
    }
}
