//! `align --rerun`: runs `unifusion-rerun` (tools/rerun-export, tested there against the rerun
//! SDK) on the finished outputs; without it, a one-line error before any work.

mod common;

use common::bin;

#[cfg(unix)]
#[test]
fn align_hands_its_outputs_to_unifusion_rerun() {
    use std::os::unix::fs::PermissionsExt;
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    common::run_ok(&["synth", "--preset", "tiny", "--frames", "2", "--out", scene.to_str().unwrap()]);
    let out = d.path().join("align");
    let rrd = d.path().join("a.rrd");
    let align = |path: &str| {
        let (s, o, r) = (scene.to_str().unwrap(), out.to_str().unwrap(), rrd.to_str().unwrap());
        bin()
            .env("PATH", path)
            .args(["align", "--scene", s, "--out", o, "--iters", "5", "--preset", "fast", "--rerun", r])
            .output()
            .unwrap()
    };
    // Not found: refused up front, nothing written.
    let o = align("/usr/bin:/bin");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("unifusion-rerun") && e.trim().lines().count() == 1, "{e}");
    assert!(!out.exists());
    // A stand-in on PATH that records its arguments and writes the recording.
    let tools = d.path().join("tools");
    std::fs::create_dir_all(&tools).unwrap();
    let stub = tools.join("unifusion-rerun");
    std::fs::write(&stub, format!("#!/bin/sh\necho \"$@\" > {}\ntouch \"$6\"\n", d.path().join("args").display())).unwrap();
    std::fs::set_permissions(&stub, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:/usr/bin:/bin", tools.display());
    let o = align(&path);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let args = std::fs::read_to_string(d.path().join("args")).unwrap();
    assert_eq!(
        args.split_whitespace().collect::<Vec<_>>(),
        ["--scene", scene.to_str().unwrap(), "--align", out.to_str().unwrap(), "--out", rrd.to_str().unwrap()]
    );
    assert!(rrd.exists() && out.join("metrics.json").exists());
}
