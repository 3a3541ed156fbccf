//! `--device gpu` end to end on whatever adapter is present (lavapipe in CI): a short Stage 2
//! run and renders agree with the CPU ones. Without an adapter the test says so and passes.

mod common;

use common::{bin, gt_alignment, rgb, run_ok, trained_tiny};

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
    // coarse stage (12 of the 60 steps) and the deformation stage (HexPlane + MLP on the
    // device) both run resident.
    let (_, b) = train_on_both(d.path(), s, 60);
    assert_eq!(b["device_steps"].as_u64(), Some(60));
}

/// `train --depth none` of `iters` steps on the CPU and on the GPU; both metrics, checked to
/// agree on the splat count and within 0.01 dB on the held-out and training views.
fn train_on_both(dir: &std::path::Path, scene: &str, iters: usize) -> (serde_json::Value, serde_json::Value) {
    train_both_with(dir, "none", scene, iters, &["--depth", "none"])
}

/// `train_on_both` with other training flags (`extra`), into `dir`/`tag`_{cpu,gpu}.
fn train_both_with(dir: &std::path::Path, tag: &str, scene: &str, iters: usize, extra: &[&str]) -> (serde_json::Value, serde_json::Value) {
    let (tc, tg) = (dir.join(format!("{tag}_cpu")), dir.join(format!("{tag}_gpu")));
    for (dev, out) in [("cpu", &tc), ("gpu", &tg)] {
        let iters = iters.to_string();
        let mut args = vec!["--device", dev, "train", "--scene", scene, "--iters", &iters, "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        run_ok(&args);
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
    // And with 2DGS's depth distortion term (its gradient through the resident backward),
    // strong enough that a device step without it would miss the CPU's figure.
    let cfg = d.path().join("distortion.toml");
    std::fs::write(&cfg, "distortion_weight = 20.0\n").unwrap();
    let (c, e) = train_both_with(d.path(), "distortion", &s, 40, &["--depth", "none", "--config", cfg.to_str().unwrap()]);
    assert_eq!(e["device_steps"].as_u64(), Some(40));
    let psnr = |m: &serde_json::Value| m["novel_view"]["psnr"].as_f64().unwrap();
    println!("PSNR without distortion {} / {}, with {} / {}", psnr(&a), psnr(&b), psnr(&c), psnr(&e));
    assert!((psnr(&a) - psnr(&c)).abs() > 0.05, "the distortion term changes the model");
}

#[test]
fn a_run_on_aligned_depth_trains_resident_on_the_gpu_as_on_the_cpu() {
    // Three frames with aligned depth and the paper's canonical-time initialisation (no
    // lifespans): the depth L1 and both normal priors from the first step, the static coarse
    // stage and the deformation stage all on the device, within 0.01 dB. Without density
    // control (`densify_until = 0`): from the first round on, a gradient statistic at the
    // threshold flips between f32 and f64 among the thousands of splats the depth init gives
    // (measured: 4,428 against 4,429 splats after 40 steps); the density rounds' hand-over is
    // the static test's. The aligned depth is the ground truth scaled by
    // 1.03-1.07 across the image: with the exact depth the splats initialised from it render
    // residuals at the L1's kink, whose sign f32 and f64 then pick differently (measured:
    // 2e-5 relative loss difference after 10 steps against 7e-7 with the scaled depth).
    if !adapter() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let s = tiny_scene(d.path(), 3);
    let al = d.path().join("align");
    gt_alignment(std::path::Path::new(&s), &al);
    for cam in std::fs::read_dir(al.join("depth")).unwrap().flatten() {
        for f in std::fs::read_dir(cam.path()).unwrap().flatten() {
            let mut z = uf_io::arrays::read_f32_2d(&f.path(), None).unwrap();
            let w = z.ncols() as f32;
            z.indexed_iter_mut().for_each(|((_, x), v)| *v *= 1.03 + 0.04 * x as f32 / w);
            uf_io::arrays::write_f32_2d(&f.path(), &z).unwrap();
        }
    }
    let cfg = d.path().join("no_density.toml");
    std::fs::write(&cfg, "densify_until = 0\n").unwrap();
    // The canonical init, then our per-frame surfels (lifespans of sigma 0.6 frames: a frame's
    // moving parts faded to 0.25 one frame away and left out two frames away, where selective
    // Adam leaves them as they are).
    for init in [Some("--canonical-init"), None] {
        let mut extra = vec!["--depth", al.to_str().unwrap(), "--config", cfg.to_str().unwrap()];
        extra.extend(init);
        let (a, b) = train_both_with(d.path(), if init.is_some() { "canonical" } else { "surfels" }, &s, 20, &extra);
        assert_eq!(b["device_steps"].as_u64(), Some(20));
        println!("{init:?}: PSNR held out: cpu {} gpu {}", a["novel_view"]["psnr"], b["novel_view"]["psnr"]);
        let abs_rel = |m: &serde_json::Value| m["novel_view"]["depth_abs_rel"].as_f64().unwrap();
        let (x, y) = (abs_rel(&a), abs_rel(&b));
        assert!((x - y).abs() <= 0.01 * x, "depth AbsRel {x} on the CPU, {y} on the GPU");
    }
}

#[test]
fn a_device_error_hands_the_run_to_the_cpu_path() {
    // A device error (injected by UNIFUSION_GPU_FAULT_AT) is said once, and the run finishes
    // on the CPU path from the host's last state. In 20 steps density control runs at 3, 6
    // and 9; injected at iteration 9, right after the last round brought the state down, no
    // device step is lost: the run ends as the CPU run does, within the 0.01 dB of the other
    // resident runs. (Over 40 steps, injected at 25, the 7 steps since the round at 18 are
    // lost: 8.02 dB against 8.41, each step there being worth ~0.06 dB.)
    if !adapter() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let s = tiny_scene(d.path(), 1);
    let (cpu, gpu) = (d.path().join("cpu"), d.path().join("gpu"));
    run_ok(&["--device", "cpu", "train", "--scene", &s, "--depth", "none", "--iters", "20", "--out", cpu.to_str().unwrap()]);
    let o = bin()
        .args(["--device", "gpu", "train", "--scene", &s, "--depth", "none", "--iters", "20", "--out", gpu.to_str().unwrap()])
        .env("UNIFUSION_GPU_FAULT_AT", "9")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let said = err.lines().filter(|l| l.starts_with("warning: GPU:")).collect::<Vec<_>>();
    assert!(said.len() == 1 && said[0].contains("injected") && said[0].contains("CPU path"), "{err}");
    let (a, b) = (metrics(&cpu), metrics(&gpu));
    assert_eq!(b["device_steps"].as_u64(), Some(9));
    assert_eq!(a["density_rounds"].as_array().unwrap().len(), 3);
    let (x, y) = (a["novel_view"]["psnr"].as_f64().unwrap(), b["novel_view"]["psnr"].as_f64().unwrap());
    println!("PSNR: cpu {x}, gpu then cpu {y}");
    assert!((x - y).abs() < 0.01, "PSNR {x} on the CPU, {y} after the fallback");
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
