//! `train --test-iterations`: the held-out scores while a model trains (metrics.json
//! `test_curve`). The point at the last iteration is the finished model, so it must score what
//! the final evaluation scores; out-of-range iterations are refused before training.

mod common;

use common::{bin, run_ok};

#[test]
fn curve_points_score_the_model_as_it_stood() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    let s = scene.to_str().unwrap();
    run_ok(&["synth", "--preset", "tiny", "--frames", "3", "--out", s]);
    let out = d.path().join("m");
    let o = out.to_str().unwrap();
    let args = ["train", "--scene", s, "--depth", "none", "--out", o, "--iters", "120", "--holdout-frame-stride", "3"];
    run_ok(&[&args[..], &["--test-iterations", "40,120"]].concat());
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let curve = m["test_curve"].as_array().unwrap();
    let its: Vec<u64> = curve.iter().map(|p| p["iteration"].as_u64().unwrap()).collect();
    assert_eq!(its, [40, 120]);
    let last = &curve[1];
    // The final model is read back from gaussians.ply, whose f32 parameters differ from the
    // trainer's f64 ones by a relative 6e-8: far under 0.01 dB of PSNR.
    for split in ["novel_view", "novel_time"] {
        let (a, b) = (last[split]["psnr"].as_f64().unwrap(), m[split]["psnr"].as_f64().unwrap());
        assert!((a - b).abs() < 0.01, "{split}: curve {a} against final {b}");
    }
    assert_eq!(last["splats"], m["splats"]);
    // Training time excludes the scoring and grows along the curve.
    let t: Vec<f64> = curve.iter().map(|p| p["seconds"].as_f64().unwrap()).collect();
    assert!(0.0 < t[0] && t[0] < t[1] && t[1] <= m["seconds"].as_f64().unwrap() + 1e-6, "{t:?} against {}", m["seconds"]);
    // An iteration the run never reaches is an error before any training.
    let bad = bin().args(args).args(["--force", "--test-iterations", "121"]).output().unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("--test-iterations: 121"), "{err}");
}

#[test]
fn a_point_at_an_opacity_reset_scores_the_model_before_it() {
    // Two runs that differ only in an opacity reset after iteration 40 (density control runs
    // to 60 of 120 here): their first 40 iterations are the same, so the points at 40 must be.
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    let s = scene.to_str().unwrap();
    run_ok(&["synth", "--preset", "tiny", "--frames", "1", "--out", s]);
    let point = |reset_every: usize| {
        let (out, cfg) = (d.path().join(format!("m{reset_every}")), d.path().join(format!("c{reset_every}.toml")));
        std::fs::write(&cfg, format!("opacity_reset_every = {reset_every}\n")).unwrap();
        let (o, c) = (out.to_str().unwrap(), cfg.to_str().unwrap());
        run_ok(&["train", "--scene", s, "--depth", "none", "--out", o, "--iters", "120", "--config", c, "--test-iterations", "40"]);
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
        m["test_curve"][0]["novel_view"]["psnr"].as_f64().unwrap()
    };
    let (reset, none) = (point(40), point(1000));
    assert_eq!(reset, none, "the point at the reset's iteration saw the reset");
}
