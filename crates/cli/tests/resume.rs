//! Crash safety: `align` killed with SIGKILL after a checkpoint and restarted with --resume
//! finishes with the same result as an uninterrupted run; outputs are never half-written.

mod common;

use common::bin;

use std::path::Path;
use std::time::{Duration, Instant};

fn read_all_depths(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    for cam in std::fs::read_dir(dir.join("depth")).unwrap() {
        let cam = cam.unwrap().path();
        for f in std::fs::read_dir(&cam).unwrap() {
            let f = f.unwrap().path();
            v.push((f.display().to_string().replace(&dir.display().to_string(), ""), std::fs::read(&f).unwrap()));
        }
    }
    v.sort();
    v
}

#[test]
fn killed_align_resumes_to_the_same_result() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    assert!(bin().args(["synth", "--preset", "tiny", "--seed", "6", "--out"]).arg(&scene).status().unwrap().success());
    let cfg = d.path().join("c.toml");
    std::fs::write(&cfg, "checkpoint_every = 25\n").unwrap();
    let args = |out: &Path| {
        let mut c = bin();
        c.args(["align", "--preset", "fast", "--iters", "300", "--scene"]).arg(&scene).arg("--out").arg(out).arg("--config").arg(&cfg);
        c
    };
    let full = d.path().join("full");
    assert!(args(&full).status().unwrap().success());
    let out = d.path().join("killed");
    let mut child = args(&out).spawn().unwrap();
    let t0 = Instant::now();
    while !out.join("checkpoint.bin").exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(150));
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run finished before it could be killed; lengthen it");
    // No temporary or partial file is left under a final name.
    assert!(!out.join("metrics.json").exists());
    let res = args(&out).arg("--resume").output().unwrap();
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    assert!(String::from_utf8_lossy(&res.stderr).contains("resuming from"));
    assert_eq!(read_all_depths(&full), read_all_depths(&out), "resumed run differs from the uninterrupted one");
    assert!(!out.join("checkpoint.bin").exists());
    // A checkpoint from another configuration is refused with a clear message.
    std::fs::copy(full.join("metrics.json"), d.path().join("m.json")).unwrap();
    let other = d.path().join("other");
    let mut c = args(&other);
    let mut child = c.spawn().unwrap();
    while !other.join("checkpoint.bin").exists() {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let r = bin()
        .args(["align", "--preset", "fast", "--iters", "301", "--resume", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&other)
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains("checkpoint.bin") && err.contains("different configuration"), "{err}");
}
