//! Helpers of the hostile-input suites (bad_input.rs, bad_outputs.rs): the binary run under
//! a 3 GiB address-space cap and a 120 s kill, so that a regression to unbounded allocation (an
//! abort) or to blocking (a kill) fails a test rather than stalling CI; scene copies and edits;
//! the one-line error check.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Address-space cap (KiB) and wall-clock limit (s) of every run of the binary.
pub const MEMORY_CAP_KIB: u64 = 3 << 20;
pub const TIME_LIMIT_S: u64 = 120;

pub fn bin() -> Command {
    let mut c = Command::new("sh");
    let script = format!("ulimit -v {MEMORY_CAP_KIB} && exec timeout -s KILL {TIME_LIMIT_S} \"$@\"");
    c.args(["-c", &script, "sh", env!("CARGO_BIN_EXE_unifusion")]);
    c
}

pub fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to).unwrap();
        }
    }
}

pub fn edit_json(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("scene.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

pub fn write_npy_f32(p: &Path, h: usize, w: usize, fill: impl Fn(usize) -> f32) {
    use ndarray_npy::WriteNpyExt;
    let a = ndarray::Array2::from_shape_fn((h, w), |(y, x)| fill(y * w + x));
    a.write_npy(std::fs::File::create(p).unwrap()).unwrap();
}

pub fn base_scene() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let out = bin().args(["synth", "--preset", "tiny", "--seed", "4", "--out"]).arg(d.path().join("s")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    d
}

pub fn assert_one_line_error(out: &std::process::Output, file: &str, word: &str, name: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{name}: exited 0");
    assert_eq!(out.status.code(), Some(1), "{name}: not a clean error exit: {err}");
    assert!(!err.contains("panicked"), "{name}: panicked: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{name}: expected one line, got {err:?}");
    assert!(lines[0].starts_with("error: "), "{name}: {err}");
    assert!(lines[0].contains(file) && lines[0].contains(word), "{name}: message {:?} lacks '{file}' / '{word}'", lines[0]);
}

/// Files under `dir` with their contents, to show that a refused command changed nothing.
pub fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}
