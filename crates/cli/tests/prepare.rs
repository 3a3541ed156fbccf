//! `unifusion prepare` on a scene reduced to images and cameras: triangulated reference
//! geometry (checked against ground truth), Depth Anything V2 priors from the tiny reference
//! model (feature `dav2`), points from a PLY, and bad inputs.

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
