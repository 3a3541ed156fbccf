//! Helpers shared by the CLI integration tests that train a small model.
#![allow(dead_code)]

pub mod hostile;

use std::path::Path;
use std::process::Command;

/// A capture in ../shared/data/real by folder name; None (the caller skips) only when
/// `UNIFUSION_SKIP_SHARED` is set, since CI must not pass by silently skipping.
pub fn shared_real(name: &str) -> Option<std::path::PathBuf> {
    let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real").join(name);
    if p.is_dir() {
        return Some(p);
    }
    assert!(std::env::var("UNIFUSION_SKIP_SHARED").is_ok(), "../shared/data/real not found (set UNIFUSION_SKIP_SHARED=1 to skip)");
    None
}

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_unifusion"))
}

pub fn run_ok(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// An image's RGB values in [0, 1].
pub fn rgb(p: &Path) -> Vec<f64> {
    image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgb8().as_raw().iter().map(|&v| v as f64 / 255.0).collect()
}

pub fn psnr(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "image sizes differ");
    let mse = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64;
    -10.0 * mse.max(1e-12).log10()
}

/// An "alignment output" holding the ground-truth depth (confidence 1), so Stage 2 trains on
/// exact geometry in a few hundred iterations.
pub fn gt_alignment(scene: &Path, out: &Path) {
    let s = uf_io::Scene::open(scene).unwrap();
    for c in s.train_indices() {
        let name = &s.cameras[c].name;
        for f in 0..s.frames() {
            let g = s.gt_depth(c, f).unwrap().unwrap();
            uf_io::arrays::write_f32_2d(&out.join("depth").join(name).join(format!("{f:05}.npy")), &g).unwrap();
            let ones = ndarray::Array2::<f32>::ones(g.dim());
            uf_io::arrays::write_f32_2d(&out.join("confidence").join(name).join(format!("{f:05}.npy")), &ones).unwrap();
        }
    }
}

/// A tiny synth scene (`frames` frames) and a model trained on it with its GT depth, on black.
pub fn trained_tiny(dir: &Path, frames: usize, iters: usize) -> (std::path::PathBuf, std::path::PathBuf) {
    let scene = dir.join("scene");
    let s = scene.to_str().unwrap();
    run_ok(&["synth", "--preset", "tiny", "--frames", &frames.to_string(), "--out", s]);
    let al = dir.join("align");
    gt_alignment(&scene, &al);
    let model = dir.join("model");
    let (a, m) = (al.to_str().unwrap(), model.to_str().unwrap());
    run_ok(&["train", "--scene", s, "--depth", a, "--out", m, "--iters", &iters.to_string(), "--background", "black"]);
    (scene, model)
}
