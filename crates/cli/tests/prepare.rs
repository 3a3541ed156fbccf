//! `unifusion prepare` on a scene reduced to images and cameras: triangulated reference
//! geometry (checked against ground truth), Depth Anything V2 priors from the tiny reference
//! model (feature `dav2`), points from a PLY, MASt3R-SfM output (round trip), and bad inputs.

mod common;

use common::{bin, run_ok};

use std::path::{Path, PathBuf};

fn run_err(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert!(!o.status.success(), "{args:?} should fail");
    let e = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(!e.contains("panicked"), "{e}");
    e
}

/// A synth scene with its mono/ and reference/ removed.
fn images_only(dir: &Path) -> PathBuf {
    let s = dir.join("scene");
    run_ok(&["synth", "--preset", "small", "--out", s.to_str().unwrap()]);
    std::fs::remove_dir_all(s.join("mono")).unwrap();
    std::fs::remove_dir_all(s.join("reference")).unwrap();
    let p = s.join("scene.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("reference_points");
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    s
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../prior/tests/fixtures/dav2_tiny/model.safetensors")
}

#[test]
fn triangulated_reference_agrees_with_ground_truth() {
    let d = tempfile::tempdir().unwrap();
    let s = images_only(d.path());
    let out = run_ok(&["prepare", "--scene", s.to_str().unwrap()]);
    // reference/ is written through a staging folder swapped in whole: none is left behind.
    let left: Vec<String> = std::fs::read_dir(&s)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    let line = out.lines().find_map(|l| l.strip_prefix("reference: ")).expect(&out);
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    let pts = v["points_matched"].as_u64().unwrap() + v["points_tracked"].as_u64().unwrap();
    let gt = &v["gt"];
    eprintln!("{line}");
    // Small scene (4 cameras 90 deg apart, 12 frames, 128x96): hundreds of points, most within
    // 5 % of the true depth (a wrong match is off by tens of percent).
    assert!(pts >= 100, "{line}");
    assert!(gt["median_abs_rel"].as_f64().unwrap() < 0.03, "{line}");
    assert!(gt["within_5pct"].as_f64().unwrap() > 0.8, "{line}");
    assert!(v["median_reprojection_px"].as_f64().unwrap() < 1.0, "{line}");
    // The image matches against the true correspondences: the inliers (within 3 px) agree to
    // well under a pixel (the refinement searches a 0.5 px grid: at most 0.35 px off from the
    // grid alone), most matches are within 1 px, and the outlier rate is reported (corners on
    // depth edges, where the true point is hidden in the other view, count as outliers).
    let m = &gt["matches"];
    assert!(m["matches"].as_u64().unwrap() >= 100, "{line}");
    assert!(m["inlier_median_px"].as_f64().unwrap() < 0.75, "{line}");
    assert!(m["within_1px"].as_f64().unwrap() > 0.5, "{line}");
    assert!(m["outlier_rate"].as_f64().unwrap() < 0.3, "{line}");
    // The scene validates with the new reference; its PLY carries confidence and frame.
    run_ok(&["check", "--scene", s.to_str().unwrap()]);
    let t = uf_io::ply::read_vertices(&s.join("reference/points.ply")).unwrap();
    assert_eq!(t.len() as u64, pts);
    assert!(t.column("confidence").unwrap().iter().all(|c| (0.0..=1.0).contains(c)));
    // Points from a PLY (static: every frame) go through the z-buffer path.
    let s2 = images_only(&d.path().join("b"));
    let ply = s.join("reference/points.ply");
    let out = run_ok(&["prepare", "--scene", s2.to_str().unwrap(), "--reference", ply.to_str().unwrap()]);
    assert!(out.contains(&format!("{pts} points")), "{out}");
    let r: ndarray::Array2<f32> = ndarray_npy::read_npy(s2.join("reference/cam00/00000.npy")).unwrap();
    assert!(r.iter().any(|&z| z > 0.0) && r.iter().all(|z| z.is_finite()));
}

#[test]
fn depth_prior_from_weights_or_a_clear_error() {
    let d = tempfile::tempdir().unwrap();
    let s = images_only(d.path());
    let sc = s.to_str().unwrap();
    let w = fixture();
    if cfg!(feature = "dav2") {
        let out = run_ok(&["prepare", "--scene", sc, "--depth-model", w.to_str().unwrap(), "--input-size", "28", "--reference", "none"]);
        assert!(out.contains("disparity maps"), "{out}");
        let m: ndarray::Array2<f32> = ndarray_npy::read_npy(s.join("mono/cam00/00000.npy")).unwrap();
        assert_eq!(m.dim(), (96, 128));
        assert!(m.iter().all(|v| v.is_finite() && *v >= 0.0) && m.iter().any(|&v| v > 0.0));
        run_ok(&["check", "--scene", sc]);
        let e = run_err(&["prepare", "--scene", sc, "--depth-model", w.to_str().unwrap(), "--encoder", "vitl", "--reference", "none"]);
        assert!(e.contains("--encoder"), "{e}");
    } else {
        let e = run_err(&["prepare", "--scene", sc, "--depth-model", w.to_str().unwrap()]);
        assert!(e.contains("--features dav2"), "{e}");
    }
    let junk = d.path().join("junk.safetensors");
    std::fs::write(&junk, b"\x08\x00\x00\x00\x00\x00\x00\x00{}garbage").unwrap();
    let e = run_err(&["prepare", "--scene", sc, "--depth-model", junk.to_str().unwrap()]);
    assert!(e.contains("junk.safetensors"), "{e}");
    let e = run_err(&["prepare", "--scene", sc, "--reference", d.path().join("nope.ply").to_str().unwrap()]);
    assert!(e.contains("nope.ply"), "{e}");
}

/// MASt3R-SfM output in the public UniFusion layout (`frame_<NNNNN>/mast3r_sfm/`, images
/// named `<camera>_<frame>`), made from the scene's GT depth and placed in a world of its own
/// by a known similarity; confidences cycle through 1..7, so those below MAtCha's 3 drop out.
/// `spoil` moves the first camera's centre in that world. Returns the similarity's scale and
/// the number of points with GT depth at or above the confidence threshold.
fn mast3r_from_gt(scene: &Path, out: &Path, spoil: f64) -> (f64, usize) {
    use uf_geom::{DMat3, DMat4, DQuat, DVec3};
    use uf_io::import::mast3r::{write_run, View};
    let s = uf_io::Scene::open(scene).unwrap();
    // scene = scale R run + t, so run = R^T (scene - t) / scale.
    let (rot, scale, t) = (DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.7), 0.37, DVec3::new(1.5, -2.0, 0.7));
    let to_run = |p: DVec3| rot.inverse() * (p - t) / scale;
    let mut kept = 0;
    for f in 0..s.frames() {
        let mut views = Vec::new();
        for (k, c) in s.train_indices().into_iter().enumerate() {
            let cam = &s.cameras[c];
            let gt = s.gt_depth(c, f).unwrap().unwrap();
            let (mut points, mut conf) = (Vec::new(), Vec::new());
            for ((row, col), &z) in gt.indexed_iter() {
                let z = if z > 0.0 { z as f64 } else { 1.0 };
                let p = to_run(cam.unproject_pixel(col, row, z));
                points.push([p.x as f32, p.y as f32, p.z as f32]);
                let cf = 1.0 + (points.len() % 7) as f32;
                kept += usize::from(cf >= 3.0 && gt[(row, col)] > 0.0);
                conf.push(if gt[(row, col)] > 0.0 { cf } else { 1.0 });
            }
            let r = DMat3::from_quat(rot.inverse()) * cam.rotation();
            let centre = to_run(cam.center()) + if k == 0 { DVec3::X * spoil } else { DVec3::ZERO };
            let cam_to_world = DMat4::from_cols(r.x_axis.extend(0.0), r.y_axis.extend(0.0), r.z_axis.extend(0.0), centre.extend(1.0));
            views.push(View { stem: format!("{}_{f:05}", cam.name), cam_to_world, points, conf });
        }
        write_run(&out.join(format!("frame_{f:05}/mast3r_sfm")), &views, s.cameras[s.train_indices()[0]].width).unwrap();
    }
    (scale, kept)
}

#[test]
fn mast3r_reference_round_trips() {
    let d = tempfile::tempdir().unwrap();
    let s = d.path().join("scene");
    run_ok(&["synth", "--preset", "tiny", "--out", s.to_str().unwrap()]);
    let m = d.path().join("mast3r");
    let (scale, kept) = mast3r_from_gt(&s, &m, 0.0);
    let out = run_ok(&["prepare", "--scene", s.to_str().unwrap(), "--reference", m.to_str().unwrap()]);
    let line = out.lines().find_map(|l| l.strip_prefix("reference: ")).expect(&out);
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    let scene = uf_io::Scene::open(&s).unwrap();
    let (train, frames) = (scene.train_indices(), scene.frames());
    assert_eq!(v["runs"].as_u64(), Some(frames as u64), "{line}");
    assert_eq!(v["views_matched"].as_u64(), Some((frames * train.len()) as u64), "{line}");
    assert_eq!(v["points_kept"].as_u64(), Some(kept as u64), "{line}");
    // The similarity is recovered: f32 points and poses, so residuals at f32 rounding.
    for sc in v["scales"].as_array().unwrap() {
        assert!((sc.as_f64().unwrap() - scale).abs() < 1e-5, "{line}");
    }
    assert!(v["max_centre_residual"].as_f64().unwrap() < 1e-5 && v["max_angle_deg"].as_f64().unwrap() < 1e-3, "{line}");
    // Each kept point lands on the pixel it came from, in its own view only, holding the GT
    // depth there (to f32 rounding through the similarity and back).
    let (mut errs, mut covered, mut valid) = (Vec::new(), 0usize, 0usize);
    for &c in &train {
        for f in 0..frames {
            let r = scene.reference(c, f).unwrap().expect("a reference map");
            let gt = scene.gt_depth(c, f).unwrap().unwrap();
            for (i, &g) in gt.iter().enumerate() {
                let z = r.depth.as_slice().unwrap()[i];
                valid += usize::from(g > 0.0);
                if z > 0.0 && g > 0.0 {
                    covered += 1;
                    errs.push(((z - g) / g).abs());
                }
            }
        }
    }
    let worst = errs.iter().copied().fold(0.0f32, f32::max);
    eprintln!("{line}\ncoverage {covered}/{valid}, largest relative error {worst:.2e}");
    assert_eq!(covered, kept, "one reference pixel per kept point ({valid} pixels with GT depth)");
    assert!(worst < 1e-5, "largest relative error {worst}");
    // A camera that does not fit the scene's is refused, naming the run's cameras.json.
    let bad = d.path().join("bad");
    mast3r_from_gt(&s, &bad, 2.0);
    let e = run_err(&["prepare", "--scene", s.to_str().unwrap(), "--reference", bad.to_str().unwrap()]);
    assert!(e.contains("cameras.json") && e.contains("do not match"), "{e}");
    // A point map whose confidences do not match its points is named.
    let pm = std::fs::read_dir(bad.join("frame_00000/mast3r_sfm/pointmaps")).unwrap().next().unwrap().unwrap().path();
    std::fs::write(&pm, r#"{"rgb": null, "points": [[0, 0, 1]], "confs": [[1, 2]]}"#).unwrap();
    let e = run_err(&["prepare", "--scene", s.to_str().unwrap(), "--reference", bad.to_str().unwrap()]);
    assert!(e.contains(pm.file_name().unwrap().to_str().unwrap()) && e.contains("1 points but 2 confidences"), "{e}");
    // A run (it holds cameras.json) without its point maps is still read as MASt3R output,
    // not handed to the COLMAP reader, and the missing point map is named.
    let run = m.join("frame_00000/mast3r_sfm");
    std::fs::remove_dir_all(run.join("pointmaps")).unwrap();
    let e = run_err(&["prepare", "--scene", s.to_str().unwrap(), "--reference", run.to_str().unwrap()]);
    assert!(e.contains("pointmaps") && e.contains(".json") && !e.to_lowercase().contains("colmap"), "{e}");
}
