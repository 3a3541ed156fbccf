//! `--device gpu` end to end on whatever adapter is present (lavapipe in CI): a short Stage 2
//! run and renders agree with the CPU ones. Without an adapter the test says so and passes.

mod common;

use common::{rgb, run_ok, trained_tiny};

fn metrics(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

/// Whether a GPU adapter opens (lavapipe in CI); says why the test is skipped when none does.
fn adapter() -> bool {
    match uf_gpu::open(uf_gpu::Choice::Gpu) {
        Ok(_) => true,
        Err(e) => {
            println!("skipped: {e} (install mesa-vulkan-drivers for lavapipe)");
            false
        }
    }
}

/// A tiny synth scene of `frames` frames in `dir`/scene.
fn tiny_scene(dir: &std::path::Path, frames: usize) -> String {
    let scene = dir.join("scene").to_str().unwrap().to_string();
    run_ok(&["synth", "--preset", "tiny", "--frames", &frames.to_string(), "--out", &scene]);
    scene
}

#[test]
fn train_and_render_on_the_gpu_agree_with_the_cpu() {
    if !adapter() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (scene, model) = trained_tiny(d.path(), 2, 60);
    let s = scene.to_str().unwrap();
    // Renders of one model: the kernels differ only in rounding (4e-7 relative, see
    // crates/splat/tests/fast.rs), far below the 8-bit quantisation of the PNGs, so a pixel
    // may move by one level where a value sits at a rounding boundary, and by no more.
    let (rc, rg) = (d.path().join("r_cpu"), d.path().join("r_gpu"));
    for (dev, out) in [("cpu", &rc), ("gpu", &rg)] {
        run_ok(&[
            "--device",
            dev,
            "render",
            "--model",
            model.to_str().unwrap(),
            "--scene",
            s,
            "--split",
            "train",
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let mut compared = 0;
    for cam in std::fs::read_dir(&rc).unwrap().flatten().filter(|e| e.path().is_dir()) {
        for img in std::fs::read_dir(cam.path()).unwrap().flatten().filter(|e| e.path().extension().is_some_and(|x| x == "png")) {
            let other = rg.join(cam.file_name()).join(img.file_name());
            let (a, b) = (rgb(&img.path()), rgb(&other));
            let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(worst <= 1.0 / 255.0 + 1e-9, "{}: a pixel moved by {} levels", other.display(), worst * 255.0);
            compared += 1;
        }
    }
    assert!(compared >= 4, "only {compared} renders compared");
    // Training for 60 iterations (before the first density round, so both runs keep the same
    // splats): per-step differences of ~1e-7 relative do not grow into a different model, so
    // the scores agree to 0.01 dB. (Past density rounds a threshold decision can flip and
    // the two runs become different, equally valid trajectories.) Two frames: the static
    // coarse stage (12 of the 60 steps) runs resident on the device, the deformation stage
    // hands back to the CPU path.
    let (_, b) = train_on_both(d.path(), s, 60);
    assert_eq!(b["device_steps"].as_u64(), Some(12));
}

/// `train --depth none` of `iters` steps on the CPU and on the GPU; both metrics, checked to
/// agree on the splat count and within 0.01 dB on the held-out and training views.
fn train_on_both(dir: &std::path::Path, scene: &str, iters: usize) -> (serde_json::Value, serde_json::Value) {
    let (tc, tg) = (dir.join("t_cpu"), dir.join("t_gpu"));
    for (dev, out) in [("cpu", &tc), ("gpu", &tg)] {
        run_ok(&[
            "--device",
            dev,
            "train",
            "--scene",
            scene,
            "--depth",
            "none",
            "--iters",
            &iters.to_string(),
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    let (a, b) = (metrics(&tc), metrics(&tg));
    assert_eq!(a["splats"], b["splats"]);
    assert_eq!(a["device_steps"].as_u64(), Some(0));
    for split in ["novel_view", "train_views"] {
        let (x, y) = (a[split]["psnr"].as_f64().unwrap(), b[split]["psnr"].as_f64().unwrap());
        assert!((x - y).abs() < 0.01, "{split}: PSNR {x} on the CPU, {y} on the GPU");
    }
    (a, b)
}

#[test]
fn a_static_scene_trains_resident_on_the_gpu_as_on_the_cpu() {
    // One frame: every step runs resident (`uf_recon::device`), 2DGS normal consistency
    // from step 9 on, through six density-control rounds (every 3 steps: one epoch of the 3
    // views), which bring the state to the host and back. The device steps in f32 what the
    // CPU steps in f64; over 40 steps the two models agree to 2e-5 dB (measured) and keep
    // the same splat counts, so the bounds are 0.01 dB and equal counts.
    if !adapter() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let s = tiny_scene(d.path(), 1);
    let (a, b) = train_on_both(d.path(), &s, 40);
    assert_eq!(b["device_steps"].as_u64(), Some(40));
    assert!(a["density_rounds"].as_array().unwrap().len() >= 5);
}

#[test]
fn bench_field_times_the_device_step_beside_the_cpu() {
    if !adapter() {
        return;
    }
    let out = run_ok(&["--device", "gpu", "bench", "field", "--points", "1024", "--steps", "1", "--no-peer"]);
    let cpu = out.lines().find(|l| l.starts_with("field points=1024") && !l.contains("device=")).expect("the CPU line");
    let dev = out.lines().find(|l| l.starts_with("field points=1024") && l.contains("device=")).expect("the device line");
    let ms = |l: &str| l.split_whitespace().find_map(|t| t.strip_prefix("ms_per_step=")).unwrap().parse::<f64>().unwrap();
    assert!(ms(cpu) > 0.0 && ms(dev) > 0.0, "{out}");
    assert!(dev.contains("cpu_over_device="), "{out}");
}

#[test]
fn align_on_the_gpu_agrees_with_the_cpu() {
    if !adapter() {
        return;
    }
    // The same Stage 1 run on the device (f32 losses and Adam moments, device-ordered
    // gradient sums) and on the CPU (f64 losses and moments): the trajectories differ only by
    // rounding, which over the first 8 iterations of this scene moved the loss by up to 0.4 %
    // and AbsRel by 0.4 % (docs/BENCHMARKS.md, session 23); 1 % bounds them here. Few
    // iterations: lavapipe is slow.
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    let s = scene.to_str().unwrap();
    run_ok(&["synth", "--preset", "tiny", "--out", s]);
    // Every step logged, so that the final loss is the sixth step's; a checkpoint every 2.
    let cfg = d.path().join("log.toml");
    std::fs::write(&cfg, "log_every = 1\ncheckpoint_every = 2\n").unwrap();
    let mut m = Vec::new();
    for dev in ["cpu", "gpu"] {
        let out = d.path().join(dev);
        let (o, c) = (out.to_str().unwrap(), cfg.to_str().unwrap());
        run_ok(&["--device", dev, "align", "--scene", s, "--out", o, "--preset", "fast", "--iters", "6", "--config", c]);
        m.push(metrics(&out));
    }
    let get = |m: &serde_json::Value, path: &[&str]| path.iter().fold(m, |v, k| &v[*k]).as_f64().unwrap();
    let (a0, a1) = (get(&m[0], &["aligned", "abs_rel"]), get(&m[1], &["aligned", "abs_rel"]));
    let (l0, l1) = (get(&m[0], &["final_loss", "total"]), get(&m[1], &["final_loss", "total"]));
    assert!((a0 - a1).abs() <= 0.01 * a0, "AbsRel cpu {a0} gpu {a1}");
    assert!((l0 - l1).abs() <= 0.01 * l0, "loss cpu {l0} gpu {l1}");
    assert_eq!(m[1]["iterations"], 6);
    assert_eq!(m[1]["final_loss"]["iter"], 6);
    // Killed after a checkpoint and resumed on the device: the checkpoint holds the device's
    // values and Adam moments (downloaded), so the run ends where the uninterrupted one does,
    // up to the same rounding (device gradient sums are not ordered).
    let out = d.path().join("killed");
    let args = |resume: bool| {
        let mut c = common::bin();
        c.args(["--device", "gpu", "align", "--preset", "fast", "--iters", "6", "--scene", s, "--config"]).arg(&cfg).arg("--out").arg(&out);
        if resume {
            c.arg("--resume");
        }
        c
    };
    let mut child = args(false).stderr(std::process::Stdio::null()).spawn().unwrap();
    let t0 = std::time::Instant::now();
    while !out.join("checkpoint.bin").exists() {
        assert!(t0.elapsed().as_secs() < 300, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(100));
    child.kill().unwrap();
    assert!(!child.wait().unwrap().success(), "the run finished before it could be killed");
    let r = args(true).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success() && err.contains("resuming from"), "{err}");
    let m2 = metrics(&out);
    let (a2, l2) = (get(&m2, &["aligned", "abs_rel"]), get(&m2, &["final_loss", "total"]));
    assert!((a2 - a1).abs() <= 0.01 * a1, "AbsRel uninterrupted {a1} resumed {a2}");
    assert!((l2 - l1).abs() <= 0.01 * l1, "loss uninterrupted {l1} resumed {l2}");
    assert_eq!(m2["final_loss"]["iter"], 6);
    // The time-embedding ablation (b) has no device kernels: refused on one line, not run.
    let te = d.path().join("te.toml");
    std::fs::write(&te, "temporal = \"time-embedding\"\n").unwrap();
    let r = common::bin()
        .args(["--device", "gpu", "align", "--preset", "fast", "--iters", "2", "--scene", s, "--config"])
        .arg(&te)
        .arg("--out")
        .arg(d.path().join("te"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    let line = err.lines().find(|l| l.starts_with("error:") && !l.contains("XDG_RUNTIME_DIR")).unwrap_or("");
    assert!(!r.status.success() && line.contains("time-embedding") && line.contains("--device cpu"), "{err}");
}
