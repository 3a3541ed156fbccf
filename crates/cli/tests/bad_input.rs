//! The bad-input suite: broken copies of a good synth scene, each run through the real binary.
//! Every case must exit non-zero with one line that names the file and the problem, and never
//! panic. Every run is capped at 3 GiB of address space and 120 s, so that a regression to
//! unbounded allocation (an abort) or to blocking (a kill) fails here rather than stalling CI.

mod common;

use common::hostile::*;
use std::path::{Path, PathBuf};
use std::process::Command;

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
        // Issue 18: one number or one file must not make a command allocate without bound,
        // block, or read outside the scene.
        ("frames 10^9", Box::new(|d: &Path| edit_json(d, |v| v["frames"] = 1_000_000_000u64.into())), "scene.json", "frames"),
        ("frames 2^64-1", Box::new(|d: &Path| edit_json(d, |v| v["frames"] = u64::MAX.into())), "scene.json", "frames"),
        ("width 10^6", Box::new(move |d: &Path| edit_json(d, |v| cam(v, "width", 1_000_000.into()))), "scene.json", "width"),
        (
            "height 10^5 x width 10^4",
            Box::new(move |d: &Path| {
                edit_json(d, |v| {
                    cam(v, "width", 10_000.into());
                    cam(v, "height", 16_000.into())
                })
            }),
            "scene.json",
            "limit",
        ),
        (
            "npy header claiming 10^10 values",
            Box::new(|d: &Path| {
                // A valid npy header for a (100000, 100000) float32 array and 16 bytes of data.
                let mut h = b"{'descr': '<f4', 'fortran_order': False, 'shape': (100000, 100000), }".to_vec();
                while !(10 + h.len() + 1).is_multiple_of(64) {
                    h.push(b' ');
                }
                h.push(b'\n');
                let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
                bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
                bytes.extend_from_slice(&h);
                bytes.extend_from_slice(&[0u8; 16]);
                std::fs::write(d.join("mono/cam00/00000.npy"), bytes).unwrap();
            }),
            "mono/cam00/00000.npy",
            "declares",
        ),
        (
            "PNG wider than any camera",
            Box::new(|d: &Path| uf_io::RgbImage::new(17_000, 1).write(&d.join("images/cam00/00000.png")).unwrap()),
            "images/cam00/00000.png",
            "larger",
        ),
        (
            "FIFO in place of scene.json",
            Box::new(|d: &Path| {
                let p = d.join("scene.json");
                std::fs::remove_file(&p).unwrap();
                assert!(Command::new("mkfifo").arg(&p).status().unwrap().success());
            }),
            "scene.json",
            "regular file",
        ),
        (
            "directory in place of an image",
            Box::new(|d: &Path| {
                let p = d.join("images/cam01/00001.png");
                std::fs::remove_file(&p).unwrap();
                std::fs::create_dir(&p).unwrap();
            }),
            "images/cam01/00001.png",
            "",
        ),
        (
            "reference_points /dev/zero",
            Box::new(|d: &Path| edit_json(d, |v| v["reference_points"] = "/dev/zero".into())),
            "scene.json",
            "inside the scene",
        ),
        (
            "reference_points escaping the scene",
            Box::new(|d: &Path| edit_json(d, |v| v["reference_points"] = "../../../etc/passwd".into())),
            "scene.json",
            "inside the scene",
        ),
        ("reference_points not a string", Box::new(|d: &Path| edit_json(d, |v| v["reference_points"] = 7.into())), "scene.json", "string"),
        (
            "scene.json with a byte-order mark and an error",
            Box::new(|d: &Path| std::fs::write(d.join("scene.json"), "\u{feff}{\"version\": 1,").unwrap()),
            "scene.json",
            "line 1",
        ),
    ]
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
    std::fs::write(sp.join("cameras.txt"), "1 KANNALA 40 30 1 1 1 1 0.5\n").unwrap();
    std::fs::write(sp.join("images.txt"), "1 1 0 0 0 0 0 0 1 a.png\n\n").unwrap();
    let imgs = d.path().join("images");
    uf_io::RgbImage::new(40, 30).write(&imgs.join("a.png")).unwrap();
    let out =
        bin().args(["import", "--colmap"]).arg(&sp).arg("--images").arg(&imgs).arg("--out").arg(d.path().join("o2")).output().unwrap();
    assert_one_line_error(&out, "cameras.txt", "KANNALA", "unknown COLMAP model");
    // An import that fails after writing its first image leaves no --out and no staging folder.
    let ns = d.path().join("ns");
    uf_io::RgbImage::new(8, 6).write(&ns.join("a.png")).unwrap();
    let pose = "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]";
    let frames = format!(r#"[{{"file_path": "a", "transform_matrix": {pose}}}, {{"file_path": "missing", "transform_matrix": {pose}}}]"#);
    std::fs::write(ns.join("transforms.json"), format!(r#"{{"camera_angle_x": 0.7, "frames": {frames}}}"#)).unwrap();
    let o3 = d.path().join("o3");
    let out = bin().args(["import", "--nerfstudio"]).arg(ns.join("transforms.json")).arg("--out").arg(&o3).output().unwrap();
    assert_one_line_error(&out, "missing", "", "import with a missing image");
    assert!(!o3.exists(), "a failed import left its output");
    let left: Vec<_> =
        std::fs::read_dir(d.path()).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains("importing")).collect();
    assert!(left.is_empty(), "a failed import left its staging folder");
    // A staged scene that does not validate names the input it came from.
    let single = format!(r#"{{"camera_angle_x": 0.7, "frames": [{{"file_path": "a", "transform_matrix": {pose}}}]}}"#);
    std::fs::write(ns.join("transforms.json"), single).unwrap();
    let out =
        bin().args(["import", "--nerfstudio"]).arg(ns.join("transforms.json")).arg("--out").arg(d.path().join("o4")).output().unwrap();
    assert_one_line_error(&out, "transforms.json", "two training cameras", "import of one camera");
    assert!(!String::from_utf8_lossy(&out.stderr).contains("importing") && !d.path().join("o4").exists());
    // With two views it lands in one piece.
    let pose2 = "[[0,0,1,4],[0,1,0,0],[-1,0,0,0],[0,0,0,1]]";
    let one = format!(
        r#"{{"camera_angle_x": 0.7, "frames": [{{"file_path": "a", "transform_matrix": {pose}}}, {{"file_path": "./a", "transform_matrix": {pose2}}}]}}"#
    );
    std::fs::write(ns.join("transforms.json"), one).unwrap();
    let out = bin().args(["import", "--nerfstudio"]).arg(ns.join("transforms.json")).arg("--out").arg(&o3).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(bin().arg("check").arg("--scene").arg(&o3).output().unwrap().status.success());
    // `report` on a directory of no run is an error, not an empty page.
    let empty = d.path().join("empty_run");
    std::fs::create_dir_all(&empty).unwrap();
    let out = bin().args(["report", "--run"]).arg(&empty).output().unwrap();
    assert_one_line_error(&out, "empty_run", "no run results", "report on an empty directory");
    assert!(!empty.join("report.html").exists());
    let out = bin().args(["synth", "--preset", "huge", "--out"]).arg(d.path().join("x")).output().unwrap();
    assert_one_line_error(&out, "", "preset", "unknown preset");
    let out = bin().args(["synth", "--width", "100000", "--out"]).arg(d.path().join("x")).output().unwrap();
    assert_one_line_error(&out, "x", "limit", "synth --width 100000");
    // An import onto an existing scene is refused and leaves it as it was; into the image
    // folder it reads from, too.
    let base = base_scene();
    let scene = base.path().join("s");
    let before = snapshot(&scene);
    std::fs::write(&t, r#"{"camera_angle_x": 0.7, "frames": []}"#).unwrap();
    let out = bin().args(["import", "--nerfstudio"]).arg(&t).arg("--out").arg(&scene).output().unwrap();
    assert_one_line_error(&out, "s", "not empty", "import onto an existing scene");
    assert!(snapshot(&scene) == before, "a refused import changed the scene");
    let out = bin().args(["import", "--colmap"]).arg(&sp).arg("--images").arg(&imgs).arg("--out").arg(imgs.join("scene")).output().unwrap();
    assert_one_line_error(&out, "scene", "inside", "import into its own image folder");
}

/// `train --depth none` for `iters` iterations with `text` written to the config file `cfg`.
fn train_with(cfg: &Path, text: &str, scene: &Path, iters: &str, out: &Path) -> std::process::Output {
    std::fs::write(cfg, text).unwrap();
    bin()
        .args(["train", "--depth", "none", "--iters", iters, "--scene"])
        .arg(scene)
        .arg("--config")
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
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
        let out = train_with(&base.path().join("bad.toml"), text, &scene, "2", &base.path().join("t"));
        assert_one_line_error(&out, "bad.toml", word, text.trim());
    }
    // Random backgrounds read the scene's alpha maps: one of the wrong size, or one without
    // the colour the image was flattened onto, is refused naming the file.
    let sj: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(scene.join("scene.json")).unwrap()).unwrap();
    let cam = sj["cameras"].as_array().unwrap().iter().find(|c| c["split"] == "train").unwrap();
    let (name, w, h) = (cam["name"].as_str().unwrap(), cam["width"].as_u64().unwrap() as u32, cam["height"].as_u64().unwrap() as u32);
    let alpha = scene.join("alpha").join(name).join("00000.png");
    std::fs::create_dir_all(alpha.parent().unwrap()).unwrap();
    image::GrayImage::new(w + 1, h).save(&alpha).unwrap();
    let random = "random_background = true\n";
    let out = train_with(&base.path().join("rb.toml"), random, &scene, "2", &base.path().join("t"));
    assert_one_line_error(&out, "alpha/", "alpha map", "an alpha map of the wrong size");
    image::GrayImage::new(w, h).save(&alpha).unwrap();
    let out = train_with(&base.path().join("rb.toml"), random, &scene, "2", &base.path().join("t"));
    assert_one_line_error(&out, "scene.json", "background", "alpha maps without a background colour");
    std::fs::remove_dir_all(scene.join("alpha")).unwrap();
    // Valid but divergent: colours leave the floating-point range within a few steps, and
    // training stops naming the cause rather than writing a NaN model.
    let out = train_with(&base.path().join("diverge.toml"), "lr_sh = 1e300\n", &scene, "20", &base.path().join("d"));
    assert_one_line_error(&out, "s", "not finite", "divergent learning rate");
    assert!(!base.path().join("d").join("gaussians.ply").exists(), "a diverged run wrote a model");
}
