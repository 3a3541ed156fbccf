//! The bad-input suite: broken copies of a good synth scene, each run through the real binary.
//! Every case must exit non-zero with one line that names the file and the problem, and never
//! panic.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_unifusion"))
}

fn copy_dir(src: &Path, dst: &Path) {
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

fn edit_json(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("scene.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn write_npy_f32(p: &Path, h: usize, w: usize, fill: impl Fn(usize) -> f32) {
    use ndarray_npy::WriteNpyExt;
    let a = ndarray::Array2::from_shape_fn((h, w), |(y, x)| fill(y * w + x));
    a.write_npy(std::fs::File::create(p).unwrap()).unwrap();
}

type Break = Box<dyn Fn(&Path)>;

fn cases() -> Vec<(&'static str, Break, &'static str, &'static str)> {
    // (name, how to break the scene, file the message must name, word it must contain)
    let cam = |v: &mut serde_json::Value, k: &str, x: serde_json::Value| v["cameras"][0][k] = x;
    vec![
        ("missing scene.json", Box::new(|d: &Path| std::fs::remove_file(d.join("scene.json")).unwrap()), "scene.json", "cannot read"),
        (
            "malformed scene.json",
            Box::new(|d: &Path| std::fs::write(d.join("scene.json"), "{\"version\": 1,").unwrap()),
            "scene.json",
            "invalid",
        ),
        ("unknown mono_kind", Box::new(|d: &Path| edit_json(d, |v| v["mono_kind"] = "metric".into())), "scene.json", "unknown variant"),
        ("unsupported version", Box::new(|d: &Path| edit_json(d, |v| v["version"] = 2.into())), "scene.json", "version"),
        ("zero fps", Box::new(|d: &Path| edit_json(d, |v| v["fps"] = 0.into())), "scene.json", "fps"),
        ("fx <= 0", Box::new(move |d: &Path| edit_json(d, |v| cam(v, "fx", (-5.0).into()))), "scene.json", "fx"),
        ("zero width", Box::new(move |d: &Path| edit_json(d, |v| cam(v, "width", 0.into()))), "scene.json", "width"),
        (
            "singular camera_to_world",
            Box::new(move |d: &Path| {
                edit_json(d, |v| cam(v, "camera_to_world", serde_json::json!([[0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 0, 1], [0, 0, 0, 1]])))
            }),
            "scene.json",
            "rigid",
        ),
        (
            "non-finite camera_to_world",
            Box::new(|d: &Path| {
                let p = d.join("scene.json");
                let s = std::fs::read_to_string(&p).unwrap().replacen(
                    "\"camera_to_world\": [\n        [\n          ",
                    "\"camera_to_world\": [\n        [\n          1e999, ",
                    1,
                );
                std::fs::write(&p, s).unwrap();
            }),
            "scene.json",
            "invalid",
        ),
        (
            "single training camera",
            Box::new(|d: &Path| {
                edit_json(d, |v| {
                    for c in v["cameras"].as_array_mut().unwrap().iter_mut().skip(1) {
                        c["split"] = "test".into();
                    }
                })
            }),
            "scene.json",
            "two training cameras",
        ),
        (
            "duplicated camera names",
            Box::new(|d: &Path| edit_json(d, |v| v["cameras"][1]["name"] = "cam00".into())),
            "scene.json",
            "duplicated",
        ),
        ("camera name with a slash", Box::new(move |d: &Path| edit_json(d, |v| cam(v, "name", "a/b".into()))), "scene.json", "name"),
        (
            "missing image",
            Box::new(|d: &Path| std::fs::remove_file(d.join("images/cam01/00002.png")).unwrap()),
            "images/cam01/00002.png",
            "missing",
        ),
        (
            "truncated PNG",
            Box::new(|d: &Path| {
                let p = d.join("images/cam00/00001.png");
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() / 3]).unwrap();
            }),
            "images/cam00/00001.png",
            "image",
        ),
        (
            "image size mismatch",
            Box::new(|d: &Path| uf_io::RgbImage::new(10, 10).write(&d.join("images/cam02/00000.png")).unwrap()),
            "images/cam02/00000.png",
            "camera is",
        ),
        (
            "missing prior",
            Box::new(|d: &Path| std::fs::remove_file(d.join("mono/cam00/00003.npy")).unwrap()),
            "mono/cam00/00003.npy",
            "missing",
        ),
        (
            "truncated npy",
            Box::new(|d: &Path| {
                let p = d.join("mono/cam01/00000.npy");
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() - 100]).unwrap();
            }),
            "mono/cam01/00000.npy",
            "npy",
        ),
        (
            "npy of wrong dtype",
            Box::new(|d: &Path| {
                use ndarray_npy::WriteNpyExt;
                ndarray::Array2::<f64>::zeros((48, 64)).write_npy(std::fs::File::create(d.join("mono/cam00/00000.npy")).unwrap()).unwrap();
            }),
            "mono/cam00/00000.npy",
            "float32",
        ),
        (
            "npy of wrong shape",
            Box::new(|d: &Path| write_npy_f32(&d.join("mono/cam00/00000.npy"), 47, 64, |_| 1.0)),
            "mono/cam00/00000.npy",
            "shape",
        ),
        (
            "NaN in the prior",
            Box::new(|d: &Path| write_npy_f32(&d.join("mono/cam02/00001.npy"), 48, 64, |i| if i == 77 { f32::NAN } else { 1.0 })),
            "mono/cam02/00001.npy",
            "non-finite",
        ),
        (
            "inf in the reference",
            Box::new(|d: &Path| write_npy_f32(&d.join("reference/cam00/00000.npy"), 48, 64, |i| if i == 5 { f32::INFINITY } else { 2.0 })),
            "reference/cam00/00000.npy",
            "non-finite",
        ),
        (
            "negative reference",
            Box::new(|d: &Path| write_npy_f32(&d.join("reference/cam01/00002.npy"), 48, 64, |_| -1.0)),
            "reference/cam01/00002.npy",
            "negative",
        ),
        (
            "confidence outside [0, 1]",
            Box::new(|d: &Path| write_npy_f32(&d.join("reference/cam01/00002.conf.npy"), 48, 64, |_| 3.0)),
            "reference/cam01/00002.conf.npy",
            "confidence",
        ),
        (
            "negative depth prior",
            Box::new(|d: &Path| {
                edit_json(d, |v| v["mono_kind"] = "depth".into());
                write_npy_f32(&d.join("mono/cam00/00000.npy"), 48, 64, |_| -1.0);
            }),
            "mono/cam00/00000.npy",
            "negative",
        ),
        ("frames count larger than the files", Box::new(|d: &Path| edit_json(d, |v| v["frames"] = 9.into())), "00004.png", "missing"),
        ("frames count smaller than the files", Box::new(|d: &Path| edit_json(d, |v| v["frames"] = 2.into())), "images/cam00", "outside"),
        ("zero frames", Box::new(|d: &Path| edit_json(d, |v| v["frames"] = 0.into())), "scene.json", "frames"),
        (
            "flow of wrong shape",
            Box::new(|d: &Path| write_npy_f32(&d.join("gt/flow/cam00/00000.npy"), 48, 64, |_| 0.0)),
            "gt/flow/cam00/00000.npy",
            "3-D",
        ),
        (
            "empty reference PLY",
            Box::new(|d: &Path| {
                std::fs::write(d.join("points.ply"), "").unwrap();
                edit_json(d, |v| v["reference_points"] = "points.ply".into());
            }),
            "points.ply",
            "PLY",
        ),
        (
            "malformed reference PLY",
            Box::new(|d: &Path| {
                std::fs::write(d.join("points.ply"), "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n").unwrap();
                edit_json(d, |v| v["reference_points"] = "points.ply".into());
            }),
            "points.ply",
            "PLY",
        ),
        ("scene directory missing", Box::new(|d: &Path| std::fs::remove_dir_all(d).unwrap()), "", "does not exist"),
    ]
}

fn base_scene() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let out = bin().args(["synth", "--preset", "tiny", "--seed", "4", "--out"]).arg(d.path().join("s")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    d
}

fn assert_one_line_error(out: &std::process::Output, file: &str, word: &str, name: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{name}: exited 0");
    assert_eq!(out.status.code(), Some(1), "{name}: not a clean error exit: {err}");
    assert!(!err.contains("panicked"), "{name}: panicked: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{name}: expected one line, got {err:?}");
    assert!(lines[0].starts_with("error: "), "{name}: {err}");
    assert!(lines[0].contains(file) && lines[0].contains(word), "{name}: message {:?} lacks '{file}' / '{word}'", lines[0]);
}

#[test]
fn every_bad_scene_gives_a_one_line_error() {
    let base = base_scene();
    let good = base.path().join("s");
    let ok = bin().arg("check").arg("--scene").arg(&good).output().unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let cases = cases();
    for (i, (name, brk, file, word)) in cases.iter().enumerate() {
        let d = base.path().join(format!("case{i}"));
        copy_dir(&good, &d);
        brk(&d);
        let out = bin().arg("check").arg("--scene").arg(&d).output().unwrap();
        assert_one_line_error(&out, file, word, name);
    }
    println!("bad-input classes checked: {}", cases.len());
}

#[test]
fn bad_importer_inputs_give_one_line_errors() {
    let d = tempfile::tempdir().unwrap();
    let t = d.path().join("transforms.json");
    std::fs::write(&t, r#"{"camera_angle_x": 0.7}"#).unwrap();
    let out = bin().args(["import", "--nerfstudio"]).arg(&t).arg("--out").arg(d.path().join("o")).output().unwrap();
    assert_one_line_error(&out, "transforms.json", "frames", "transforms without frames");
    let sp: PathBuf = d.path().join("sparse");
    std::fs::create_dir_all(&sp).unwrap();
    std::fs::write(sp.join("cameras.txt"), "1 FOV 40 30 1 1 1 1 0.5\n").unwrap();
    std::fs::write(sp.join("images.txt"), "1 1 0 0 0 0 0 0 1 a.png\n\n").unwrap();
    let imgs = d.path().join("images");
    uf_io::RgbImage::new(40, 30).write(&imgs.join("a.png")).unwrap();
    let out =
        bin().args(["import", "--colmap"]).arg(&sp).arg("--images").arg(&imgs).arg("--out").arg(d.path().join("o2")).output().unwrap();
    assert_one_line_error(&out, "sparse", "FOV", "unsupported COLMAP model");
    let out = bin().args(["synth", "--preset", "huge", "--out"]).arg(d.path().join("x")).output().unwrap();
    assert_one_line_error(&out, "", "preset", "unknown preset");
}

#[test]
fn bad_training_configs_give_one_line_errors() {
    let base = base_scene();
    let scene = base.path().join("s");
    for (text, word) in [
        ("dynamic_sigma = 0.0\n", "dynamic_sigma"),
        ("dynamic_stride = 0\n", "stride"),
        ("no_such_field = 1\n", "no_such_field"),
        ("max_sh_degree = 4\n", "max_sh_degree"),
        ("densify_grad_threshold = -1.0\n", "densify_grad_threshold"),
        ("[deform]\nfeatures = 100000\n", "deform"),
        ("random_init = 100000000000\n", "random_init"),
    ] {
        let cfg = base.path().join("bad.toml");
        std::fs::write(&cfg, text).unwrap();
        let out = bin()
            .args(["train", "--depth", "none", "--iters", "2", "--scene"])
            .arg(&scene)
            .arg("--config")
            .arg(&cfg)
            .arg("--out")
            .arg(base.path().join("t"))
            .output()
            .unwrap();
        assert_one_line_error(&out, "bad.toml", word, text.trim());
    }
}
