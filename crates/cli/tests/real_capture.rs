//! Stage 2 on a real capture (the CMU Panoptic sequence in ../shared/data/real, Dynamic 3D
//! Gaussians layout): the Def-2DGS baseline (`--depth none`) from triangulated reference points
//! must end with a real model, not a collapsed one (a handful of splats rendering a flat
//! image): enough splats, training views clearly better than their mean colour, renders with
//! structure.

mod common;

use common::{run_ok, shared_real};

/// PSNR of an image against its own mean colour: what a flat render would score.
fn flat_psnr(img: &[f32]) -> f64 {
    let n = img.len() / 3;
    let mean: Vec<f64> = (0..3).map(|c| img.iter().skip(c).step_by(3).map(|&v| v as f64).sum::<f64>() / n as f64).collect();
    let mse = img.iter().enumerate().map(|(i, &v)| (v as f64 - mean[i % 3]).powi(2)).sum::<f64>() / img.len() as f64;
    -10.0 * mse.log10()
}

#[test]
fn def_2dgs_on_a_real_capture_does_not_collapse() {
    let Some(src) = shared_real("panoptic_basketball") else { return };
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    let s = scene.to_str().unwrap();
    run_ok(&["import", "--d3dgs", src.to_str().unwrap(), "--frames", "0:4", "--downscale", "4", "--out", s]);
    run_ok(&["prepare", "--scene", s, "--reference", "triangulate"]);
    let out = d.path().join("none");
    run_ok(&["train", "--scene", s, "--depth", "none", "--out", out.to_str().unwrap(), "--iters", "600", "--background", "mean"]);
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let splats = m["splats"].as_u64().unwrap();
    let initial = m["initial_splats"].as_u64().unwrap();
    assert!(splats >= 2 * initial && splats >= 1_000, "{initial} -> {splats} splats: the model did not grow");
    // Flat images of the training views' own mean colours score this (averaged over views).
    let sc = uf_io::Scene::open(&scene).unwrap();
    let flats: Vec<f64> = sc
        .train_indices()
        .iter()
        .flat_map(|&c| (0..4).map(move |f| (c, f)))
        .map(|(c, f)| flat_psnr(&sc.image(c, f).unwrap().data))
        .collect();
    let flat = flats.iter().sum::<f64>() / flats.len() as f64;
    let train_psnr = m["train_views"]["psnr"].as_f64().unwrap();
    assert!(train_psnr > flat + 4.0, "training views {train_psnr:.2} dB against {flat:.2} dB for flat images");
    // The renders have structure: a training view's pixels vary like its photograph's, not a
    // flat fill (a collapsed model's near-uniform render scores 35 dB and more against its own
    // mean, a photograph ~19 dB). The held-out cameras, 45 degrees from every training camera
    // with 22 SfM points to start from, are reported but not judged: what they see was barely
    // fitted (their renders are smooth guesses, in session 6 and now).
    let renders = d.path().join("train_renders");
    run_ok(&[
        "render",
        "--model",
        out.to_str().unwrap(),
        "--scene",
        s,
        "--split",
        "train",
        "--frames",
        "0",
        "--out",
        renders.to_str().unwrap(),
    ]);
    let ci = sc.train_indices()[0];
    let cam = &sc.cameras[ci];
    let img = uf_io::RgbImage::read(&renders.join(&cam.name).join("00000.png"), Some((cam.width, cam.height))).unwrap();
    let psnr_flat_render = flat_psnr(&img.data);
    let gt_flat = flat_psnr(&sc.image(ci, 0).unwrap().data);
    eprintln!(
        "real capture: {initial} -> {splats} splats, training views {train_psnr:.2} dB (flat {flat:.2} dB), training render against its mean {psnr_flat_render:.1} dB (photograph {gt_flat:.1} dB), held-out PSNR {:.2}",
        m["novel_view"]["psnr"].as_f64().unwrap()
    );
    assert!(
        psnr_flat_render < gt_flat + 4.0,
        "training-view render is nearly flat (PSNR against its mean {psnr_flat_render:.1} dB, the photograph's {gt_flat:.1} dB)"
    );
}
