//! Training over random backgrounds (`random_background`) on a scene imported from RGBA images
//! (NeRF-synthetic lego in ../shared/data/real, 50x50): the model's coverage must follow the
//! photographs' alpha. Over a fixed white background a pixel's alpha is free wherever the
//! object is white-ish or absent (white over white costs nothing), so the model's alpha is
//! only loosely tied to the photographs'; over random backgrounds every pixel's alpha is seen.
//! And whatever `--background` training uses, the targets and the held-out images are the
//! photographs over that colour, not over the one `import` flattened them onto.

mod common;

use common::{run_ok, shared_real};
use std::path::{Path, PathBuf};

/// Mean |rendered alpha - photograph alpha| over every fifth training view, the rendered alpha
/// from renders over white and over black: alpha = 1 - (white - black).
fn alpha_error(d: &Path, scene: &Path, model: &Path) -> f64 {
    let sc = uf_io::Scene::open(scene).unwrap();
    let render = |bg: &str| {
        let out = d.join(format!("{}_{bg}", model.file_name().unwrap().to_str().unwrap()));
        let (m, s, o) = (model.to_str().unwrap(), scene.to_str().unwrap(), out.to_str().unwrap());
        run_ok(&["render", "--model", m, "--scene", s, "--split", "train", "--background", bg, "--out", o]);
        out
    };
    let (white, black) = (render("white"), render("black"));
    let (mut sum, mut n) = (0.0, 0usize);
    for &c in sc.train_indices().iter().step_by(5) {
        let cam = &sc.cameras[c];
        let (alpha, _) = sc.alpha(c, 0).unwrap().expect("lego keeps its alpha");
        let read = |dir: &Path| uf_io::RgbImage::read(&dir.join(&cam.name).join("00000.png"), Some((cam.width, cam.height))).unwrap();
        let (w, b) = (read(&white), read(&black));
        for (i, &a) in alpha.iter().enumerate() {
            let rendered = (0..3).map(|k| 1.0 - (w.data[3 * i + k] - b.data[3 * i + k]) as f64).sum::<f64>() / 3.0;
            sum += (rendered - a as f64).abs();
            n += 1;
        }
    }
    sum / n as f64
}

/// lego imported at 50x50 into a new temporary directory: (the directory, the scene in it).
fn lego_50() -> Option<(tempfile::TempDir, PathBuf)> {
    let lego = shared_real("nerf_synthetic_lego_200")?;
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    run_ok(&[
        "import",
        "--nerfstudio",
        lego.join("transforms_train.json").to_str().unwrap(),
        "--downscale",
        "4",
        "--out",
        scene.to_str().unwrap(),
    ]);
    Some((d, scene))
}

#[test]
fn random_backgrounds_tie_the_models_alpha_to_the_photographs() {
    let Some((d, scene)) = lego_50() else { return };
    let s = scene.to_str().unwrap();
    // 20,000 random surfels to start rather than 3DGS's 100,000: at 50x50 they fill the views
    // as well, and the runs take a fifth of the time.
    let (random_cfg, fixed_cfg) = (d.path().join("random.toml"), d.path().join("fixed.toml"));
    std::fs::write(&random_cfg, "random_init = 20000\nrandom_background = true\n").unwrap();
    std::fs::write(&fixed_cfg, "random_init = 20000\n").unwrap();
    let train = |name: &str, extra: &[&str]| {
        let out = d.path().join(name);
        // The sparse-camera settings this test was measured with (lego's 100 cameras would
        // otherwise get `dense`).
        let args = [
            "train",
            "--scene",
            s,
            "--depth",
            "none",
            "--background",
            "white",
            "--preset",
            "default",
            "--iters",
            "600",
            "--out",
            out.to_str().unwrap(),
        ];
        run_ok(&[&args[..], extra].concat());
        out
    };
    let random = train("random", &["--config", random_cfg.to_str().unwrap()]);
    let fixed = train("fixed", &["--config", fixed_cfg.to_str().unwrap()]);
    let (er, ef) = (alpha_error(d.path(), &scene, &random), alpha_error(d.path(), &scene, &fixed));
    eprintln!("mean |rendered - photograph alpha|: random backgrounds {er:.4}, fixed white {ef:.4}");
    assert!(er < 0.7 * ef, "random backgrounds {er:.4}, fixed white {ef:.4}");
}

#[test]
fn an_rgba_scene_trains_and_scores_over_the_background_asked_for() {
    // lego is flattened onto white at import; `train` defaults to black. Before the targets
    // and held-out images were re-composited, the black run fitted white-flattened images
    // over black (15.2 dB held out, against 27.7 for white, in session 20).
    let Some((d, scene)) = lego_50() else { return };
    let s = scene.to_str().unwrap();
    let cfg = d.path().join("c.toml");
    std::fs::write(&cfg, "random_init = 20000\n").unwrap();
    let held_out = |bg: &str| {
        let out = d.path().join(bg);
        let c = cfg.to_str().unwrap();
        run_ok(&[
            "train",
            "--scene",
            s,
            "--depth",
            "none",
            "--background",
            bg,
            "--iters",
            "600",
            "--preset",
            "default",
            "--config",
            c,
            "--out",
            out.to_str().unwrap(),
        ]);
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
        (m["novel_view"]["psnr"].as_f64().unwrap(), out)
    };
    let ((black, black_dir), (white, _)) = (held_out("black"), held_out("white"));
    eprintln!("held-out PSNR over black {black:.2} dB, over white {white:.2} dB");
    assert!(black > 25.0 && white > 25.0 && (black - white).abs() < 2.0, "black {black:.2}, white {white:.2}");

    // `eval --renders` on the saved renders over black scores what training reported: the
    // images composited onto the background their render.json records (the renders are 8-bit
    // PNGs, training scored the floats: 0.1 dB covers that rounding). Without the record it
    // can only compare with the stored white-flattened images, and says so; `--background`
    // names the colour instead.
    let renders = black_dir.join("renders").join("test");
    let eval = |extra: &[&str]| {
        let j = d.path().join("eval.json");
        let args = ["eval", "--scene", s, "--renders", renders.to_str().unwrap(), "--out", j.to_str().unwrap()];
        run_ok(&[&args[..], extra].concat());
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
        m["psnr"].as_f64().unwrap()
    };
    let recorded = eval(&[]);
    assert!((recorded - black).abs() < 0.1, "eval --renders {recorded:.3} dB, training reported {black:.3}");
    std::fs::remove_file(renders.join("render.json")).unwrap();
    let unrecorded = eval(&[]);
    assert!(unrecorded < black - 5.0, "black renders against white-flattened images: {unrecorded:.2} dB");
    let named = eval(&["--background", "black"]);
    assert!((named - recorded).abs() < 1e-9, "--background black {named} vs render.json {recorded}");
}

#[test]
fn random_backgrounds_train_resident_on_the_gpu_as_on_the_cpu() {
    // The device recomposites each target onto the colour the host draws, as the CPU step
    // does (same draws, same order): 16 steps (before the first density round: 100 views per
    // epoch) agree within 0.01 dB, as the other resident runs (crates/cli/tests/gpu.rs).
    if uf_gpu::open(uf_gpu::Choice::Gpu).is_err() {
        println!("skipped: no GPU adapter (install mesa-vulkan-drivers for lavapipe)");
        return;
    }
    let Some((d, scene)) = lego_50() else { return };
    let cfg = d.path().join("random.toml");
    std::fs::write(&cfg, "random_init = 2000\nrandom_background = true\n").unwrap();
    let mut psnr = Vec::new();
    for dev in ["cpu", "gpu"] {
        let out = d.path().join(dev);
        let (s, c, o) = (scene.to_str().unwrap(), cfg.to_str().unwrap(), out.to_str().unwrap());
        run_ok(&["--device", dev, "train", "--scene", s, "--depth", "none", "--iters", "16", "--config", c, "--out", o]);
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
        if dev == "gpu" {
            assert_eq!(m["device_steps"].as_u64(), Some(16));
        }
        psnr.push(m["train_views"]["psnr"].as_f64().unwrap());
    }
    println!("training views PSNR: cpu {} gpu {}", psnr[0], psnr[1]);
    assert!((psnr[0] - psnr[1]).abs() < 0.01, "PSNR {} on the CPU, {} on the GPU", psnr[0], psnr[1]);
}

#[test]
fn a_capture_with_many_cameras_trains_with_the_dense_preset_unless_one_is_named() {
    let Some((d, scene)) = lego_50() else { return };
    let s = scene.to_str().unwrap();
    let config = |name: &str, extra: &[&str]| {
        let out = d.path().join(name);
        let cfg = d.path().join("small.toml");
        std::fs::write(&cfg, "random_init = 2000\n").unwrap();
        let args =
            ["train", "--scene", s, "--depth", "none", "--iters", "2", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()];
        run_ok(&[&args[..], extra].concat());
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("model.json")).unwrap()).unwrap();
        let c = &m["config"];
        (c["lambda_dssim"].as_f64().unwrap(), c["normal_weight"].as_f64().unwrap(), c["densify_grad_threshold"].as_f64().unwrap())
    };
    // 100 training cameras: `dense`'s numbers, and a named preset wins.
    let dense = uf_recon::TrainConfig::preset("dense").unwrap();
    let default = uf_recon::TrainConfig::default();
    assert_eq!(config("unnamed", &[]), (dense.lambda_dssim, dense.normal_weight, dense.densify_grad_threshold));
    assert_eq!(config("named", &["--preset", "default"]), (default.lambda_dssim, default.normal_weight, default.densify_grad_threshold));
}
