//! The whole pipeline through the real binary on a tiny scene: synth, align, train with and
//! without aligned depth, render, export, report.

mod common;

use common::bin;

#[test]
fn quick_demo_runs_the_whole_pipeline() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let r = bin().args(["demo", "--quick", "--out"]).arg(&out).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(stdout.contains("report:") && stdout.contains("PSNR"), "{stdout}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    for needle in ["Stage 1", "Stage 2", "initial depth", "data:image/png;base64", "<svg"] {
        assert!(html.contains(needle), "report lacks {needle}");
    }
    for p in [
        "align/metrics.json",
        "align/points/00000.ply",
        "train_aligned/gaussians.ply",
        "train_aligned/model.json",
        "train_none/metrics.json",
        "train_aligned/renders/test/test00/00000.png",
    ] {
        assert!(out.join(p).exists(), "missing {p}");
    }
    // eval on the run: the aligned depth against ground truth, recomputed here from the files
    // (aligned depth is positive everywhere, so every pixel with ground truth counts), and the
    // held-out renders.
    let ev = d.path().join("eval.json");
    let eval = |mode: &str, dir: &str| -> serde_json::Value {
        let r = bin().args(["eval", "--scene"]).arg(out.join("scene")).arg(mode).arg(out.join(dir)).arg("--out").arg(&ev).output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        serde_json::from_str(&std::fs::read_to_string(&ev).unwrap()).unwrap()
    };
    let m = eval("--aligned", "align");
    let (mut sum, mut n) = (0.0, 0usize);
    for v in m["per_view"].as_array().unwrap() {
        let (c, f) = (v["camera"].as_str().unwrap(), v["frame"].as_u64().unwrap());
        let p: ndarray::Array2<f32> = ndarray_npy::read_npy(out.join(format!("align/depth/{c}/{f:05}.npy"))).unwrap();
        let g: ndarray::Array2<f32> = ndarray_npy::read_npy(out.join(format!("scene/gt/depth/{c}/{f:05}.npy"))).unwrap();
        for (&p, &g) in p.iter().zip(g.iter()).filter(|(_, &g)| g > 0.0) {
            sum += ((p - g).abs() / g) as f64;
            n += 1;
        }
    }
    let abs_rel = m["abs_rel"].as_f64().unwrap();
    assert!(n > 0 && (abs_rel - sum / n as f64).abs() < 1e-9, "{abs_rel} vs {}", sum / n as f64);
    let m = eval("--renders", "train_aligned/renders/test");
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("train_aligned/metrics.json")).unwrap()).unwrap();
    // The same pairs as the model's held-out score; the PNGs are quantised to 8 bits (the
    // error of rounding, 1/255 uniform, is far below the render error at these PSNRs).
    assert_eq!(m["images"], t["novel_view"]["images"]);
    assert!((m["psnr"].as_f64().unwrap() - t["novel_view"]["psnr"].as_f64().unwrap()).abs() < 0.1, "{m} vs {}", t["novel_view"]);
    // Render the trained model and export a frame as a standard PLY.
    let rd = d.path().join("renders");
    let r = bin()
        .args(["render", "--model"])
        .arg(out.join("train_aligned"))
        .arg("--scene")
        .arg(out.join("scene"))
        .args(["--split", "train", "--frames", "0,2", "--out"])
        .arg(&rd)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(rd.join("cam00/00002.png").exists() && rd.join("cam00/00002.depth.npy").exists());
    let orb = d.path().join("orbit");
    let r = bin()
        .args(["render", "--model"])
        .arg(out.join("train_aligned"))
        .arg("--scene")
        .arg(out.join("scene"))
        .args(["--orbit", "4", "--out"])
        .arg(&orb)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(orb.join("orbit.gif").exists() && orb.join("orbit_003.png").exists());
    // With ffmpeg on PATH (a stand-in that records its arguments and writes the output file),
    // the orbit is also encoded to MP4 from the numbered PNGs.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let fake = d.path().join("fakebin");
        std::fs::create_dir_all(&fake).unwrap();
        let script = fake.join("ffmpeg");
        let log = d.path().join("ffmpeg_args.txt");
        std::fs::write(&script, format!("#!/bin/sh\necho \"$@\" > '{}'\nfor a; do last=$a; done\ntouch \"$last\"\n", log.display()))
            .unwrap();
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
        let path = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap_or_default());
        let orb2 = d.path().join("orbit2");
        let r = bin()
            .env("PATH", path)
            .args(["render", "--model"])
            .arg(out.join("train_aligned"))
            .arg("--scene")
            .arg(out.join("scene"))
            .args(["--orbit", "4", "--out"])
            .arg(&orb2)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let args = std::fs::read_to_string(&log).unwrap();
        assert!(args.contains("orbit_%03d.png") && args.contains("libx264") && args.contains("yuv420p"), "{args}");
        assert!(orb2.join("orbit.mp4").exists() && orb2.join("orbit.gif").exists());
    }
    let e = d.path().join("f3.ply");
    let r = bin().args(["export", "--model"]).arg(out.join("train_aligned")).args(["--frame", "3", "--out"]).arg(&e).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let g = uf_splat::Gaussians::read_ply(&e).unwrap();
    assert!(!g.is_empty());
    // The actor's per-frame surfels live near their own frame: frame 3 exports fewer splats
    // than the canonical set holds.
    assert!(out.join("train_aligned/lifespans.npy").exists());
    let canon = uf_splat::Gaussians::read_ply(&out.join("train_aligned/gaussians.ply")).unwrap();
    assert!(g.len() < canon.len(), "{} of {}", g.len(), canon.len());
    // The demo trains on the training images' mean colour as background.
    let info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("train_aligned/model.json")).unwrap()).unwrap();
    let bg: Vec<f64> = info["config"]["background"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!(bg.iter().all(|&c| c > 0.05 && c < 0.95), "{bg:?}");
    // A static PLY rendered from a camera.json.
    let scene: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("scene/scene.json")).unwrap()).unwrap();
    let cj = d.path().join("camera.json");
    std::fs::write(&cj, serde_json::to_string(&scene["cameras"][0]).unwrap()).unwrap();
    let sr = d.path().join("static");
    let r = bin().args(["render", "--ply"]).arg(&e).arg("--camera").arg(&cj).arg("--out").arg(&sr).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for f in ["rgb.png", "rgb.npy", "alpha.npy", "depth.npy", "median_depth.npy", "normal.npy"] {
        assert!(sr.join(f).exists(), "missing {f}");
    }
    // A single camera needs no name or split; it renders the same image.
    let mut bare = scene["cameras"][0].clone();
    bare.as_object_mut().unwrap().retain(|k, _| k != "name" && k != "split");
    std::fs::write(&cj, serde_json::to_string(&bare).unwrap()).unwrap();
    let sr2 = d.path().join("static_bare");
    let r = bin().args(["render", "--ply"]).arg(&e).arg("--camera").arg(&cj).arg("--out").arg(&sr2).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(std::fs::read(sr.join("rgb.npy")).unwrap(), std::fs::read(sr2.join("rgb.npy")).unwrap());
}
