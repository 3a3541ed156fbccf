//! The bad-input suite: broken copies of a good synth scene, each run through the real binary.
//! Every case must exit non-zero with one line that names the file and the problem, and never
//! panic. Every run is capped at 3 GiB of address space and 120 s, so that a regression to
//! unbounded allocation (an abort) or to blocking (a kill) fails here rather than stalling CI.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Address-space cap (KiB) and wall-clock limit (s) of every run of the binary.
const MEMORY_CAP_KIB: u64 = 3 << 20;
const TIME_LIMIT_S: u64 = 120;

fn bin() -> Command {
    let mut c = Command::new("sh");
    let script = format!("ulimit -v {MEMORY_CAP_KIB} && exec timeout -s KILL {TIME_LIMIT_S} \"$@\"");
    c.args(["-c", &script, "sh", env!("CARGO_BIN_EXE_unifusion")]);
    c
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
    // Valid but divergent: colours leave the floating-point range within a few steps, and
    // training stops naming the cause rather than writing a NaN model.
    let out = train_with(&base.path().join("diverge.toml"), "lr_sh = 1e300\n", &scene, "20", &base.path().join("d"));
    assert_one_line_error(&out, "s", "not finite", "divergent learning rate");
    assert!(!base.path().join("d").join("gaussians.ply").exists(), "a diverged run wrote a model");
}

/// Files under `dir` with their contents, to show that a refused command changed nothing.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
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

#[test]
fn outputs_aimed_at_inputs_are_refused_and_change_nothing() {
    let base = base_scene();
    let scene = base.path().join("s");
    let model = base.path().join("m");
    let out = bin().args(["train", "--depth", "none", "--iters", "2", "--scene"]).arg(&scene).arg("--out").arg(&model).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (scene_before, model_before) = (snapshot(&scene), snapshot(&model));
    let s = scene.to_str().unwrap();
    let m = model.to_str().unwrap();
    let images = format!("{s}/images");
    let ply = format!("{m}/gaussians.ply");
    let json = format!("{m}/model.json");
    let cases: Vec<(&str, Vec<&str>, &str)> = vec![
        ("align into the scene", vec!["align", "--scene", s, "--iters", "2", "--out", &images], "images"),
        ("train into the scene", vec!["train", "--depth", "none", "--iters", "2", "--scene", s, "--out", s], "s"),
        ("render over the ground-truth images", vec!["render", "--model", m, "--scene", s, "--out", &images], "images"),
        ("export over the model's splats", vec!["export", "--model", m, "--frame", "0", "--out", &ply], "gaussians.ply"),
        ("export over model.json", vec!["export", "--model", m, "--frame", "0", "--out", &json], "model.json"),
    ];
    for (name, args, file) in &cases {
        let out = bin().args(args).output().unwrap();
        assert_one_line_error(&out, file, "inside", name);
    }
    assert!(snapshot(&scene) == scene_before, "a refused command changed the scene");
    assert!(snapshot(&model) == model_before, "a refused command changed the model");
    // What stays allowed: export into the model's own frames/ folder.
    let out = bin().args(["export", "--model", m, "--frame", "0"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    println!("output-guard cases checked: {}", cases.len());
    // A model.json naming an SH degree the splats cannot have.
    let mj = model.join("model.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&mj).unwrap()).unwrap();
    let degree = v["sh_degree"].clone();
    v["sh_degree"] = 5.into();
    std::fs::write(&mj, v.to_string()).unwrap();
    let out = bin().args(["export", "--model", m, "--frame", "0"]).output().unwrap();
    assert_one_line_error(&out, "model.json", "sh_degree", "model.json sh_degree 5");
    // Lifespans with a NaN centre frame.
    v["sh_degree"] = degree;
    std::fs::write(&mj, v.to_string()).unwrap();
    let ply = std::fs::read(model.join("gaussians.ply")).unwrap();
    let header = String::from_utf8_lossy(&ply[..ply.len().min(2000)]).to_string();
    let n: usize = header.lines().find_map(|l| l.strip_prefix("element vertex ")).unwrap().trim().parse().unwrap();
    write_npy_f32(&model.join("lifespans.npy"), n, 2, |i| if i == 2 * (n / 2) { f32::NAN } else { 1.0 });
    let out = bin().args(["export", "--model", m, "--frame", "0"]).output().unwrap();
    assert_one_line_error(&out, "lifespans.npy", "lifespan", "NaN lifespan");
}

#[test]
fn a_failed_checkpoint_write_loses_no_finished_run() {
    // checkpoint.bin as a directory: every checkpoint write (temporary file, then rename onto
    // it) fails, as on a full disk.
    let base = base_scene();
    let scene = base.path().join("s");
    let cfg = base.path().join("ckpt.toml");
    std::fs::write(&cfg, "checkpoint_every = 1\n").unwrap();
    for (cmd, out, product) in [("train", "t", "model.json"), ("align", "a", "metrics.json")] {
        let o = base.path().join(out);
        std::fs::create_dir_all(o.join("checkpoint.bin")).unwrap();
        let mut c = bin();
        // --force: the directory holds a file of no run (the broken checkpoint.bin).
        c.arg(cmd).arg("--scene").arg(&scene).args(["--iters", "3", "--force", "--config"]).arg(&cfg).arg("--out").arg(&o);
        if cmd == "train" {
            c.args(["--depth", "none"]);
        }
        let r = c.output().unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{cmd}: {err}");
        assert!(err.contains("warning") && err.contains("checkpoint"), "{cmd}: {err}");
        assert!(o.join(product).is_file(), "{cmd}: no {product} after a failed checkpoint");
    }
}

#[test]
fn resume_refuses_a_checkpoint_of_another_scene_or_kind() {
    let base = base_scene();
    let scene = base.path().join("s");
    let other = base.path().join("other");
    let out = bin().args(["synth", "--preset", "tiny", "--seed", "5", "--out"]).arg(&other).output().unwrap();
    assert!(out.status.success());
    // Checkpoints are built directly: an align checkpoint offered to train, and a train
    // checkpoint of scene `other` offered for `scene`.
    let t_out = base.path().join("t");
    std::fs::create_dir_all(&t_out).unwrap();
    let other_fp = uf_io::Scene::open(&other).unwrap().fingerprint();
    uf_io::checkpoint::save(&t_out.join("checkpoint.bin"), uf_io::checkpoint::Kind::Train, other_fp, &0u32).unwrap();
    let r = bin()
        .args(["train", "--depth", "none", "--iters", "2", "--resume", "--force", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&t_out)
        .output()
        .unwrap();
    assert_one_line_error(&r, "checkpoint.bin", "another scene", "train checkpoint of another scene");
    let fp = uf_io::Scene::open(&scene).unwrap().fingerprint();
    uf_io::checkpoint::save(&t_out.join("checkpoint.bin"), uf_io::checkpoint::Kind::Align, fp, &0u32).unwrap();
    let r = bin()
        .args(["train", "--depth", "none", "--iters", "2", "--resume", "--force", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&t_out)
        .output()
        .unwrap();
    assert_one_line_error(&r, "checkpoint.bin", "alignment", "align checkpoint given to train");
    std::fs::write(t_out.join("checkpoint.bin"), b"not a checkpoint at all").unwrap();
    let r = bin().args(["align", "--iters", "2", "--resume", "--force", "--scene"]).arg(&scene).arg("--out").arg(&t_out).output().unwrap();
    assert_one_line_error(&r, "checkpoint.bin", "not a unifusion checkpoint", "garbage checkpoint given to align");
}

#[test]
fn an_output_directory_belongs_to_one_run() {
    // Each refusal is counted for the suite's printed total.
    let refused = std::cell::Cell::new(0);
    let refuse = |out: &std::process::Output, file: &str, word: &str, name: &str| {
        assert_one_line_error(out, file, word, name);
        refused.set(refused.get() + 1);
    };
    let base = base_scene();
    let scene = base.path().join("s");
    let other = base.path().join("other");
    assert!(bin().args(["synth", "--preset", "tiny", "--seed", "5", "--out"]).arg(&other).output().unwrap().status.success());
    let t = base.path().join("t");
    let train = |scene: &Path, extra: &[&str]| {
        bin().args(["train", "--depth", "none", "--iters", "2", "--scene"]).arg(scene).arg("--out").arg(&t).args(extra).output().unwrap()
    };
    let ok = train(&scene, &[]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert!(t.join("run.json").is_file() && !t.join(".unifusion.lock").exists());
    // The same run again is fine; another scene, another kind or a live writer is refused.
    assert!(train(&scene, &[]).status.success());
    refuse(&train(&other, &[]), "t", "another scene", "train over another scene's model");
    let a = bin().args(["align", "--iters", "2", "--scene"]).arg(&scene).arg("--out").arg(&t).output().unwrap();
    refuse(&a, "t", "train output", "align over a model");
    std::fs::write(t.join(".unifusion.lock"), "1").unwrap();
    refuse(&train(&scene, &[]), "t", "process 1", "a second writer");
    std::fs::remove_file(t.join(".unifusion.lock")).unwrap();
    // A directory of someone's files is not taken without --force.
    let docs = base.path().join("docs");
    std::fs::create_dir_all(&docs).unwrap();
    std::fs::write(docs.join("notes.txt"), "mine").unwrap();
    let r = bin().args(["train", "--depth", "none", "--iters", "2", "--scene"]).arg(&scene).arg("--out").arg(&docs).output().unwrap();
    refuse(&r, "docs", "holds no run", "train into a folder of other files");
    // render, export --frames and prepare follow the same rules. (Now t holds the model of
    // `scene`; the renders are of `scene` too.)
    let (m, s) = (t.to_str().unwrap(), scene.to_str().unwrap());
    let r_out = base.path().join("renders");
    let render = |scene: &str, out: &Path, extra: &[&str]| {
        bin().args(["render", "--model", m, "--scene", scene, "--frames", "0", "--out"]).arg(out).args(extra).output().unwrap()
    };
    let ok = render(s, &r_out, &[]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert!(render(s, &r_out, &[]).status.success(), "rendering again into its own folder");
    refuse(&render(s, &docs, &[]), "docs", "holds no run", "render into a folder of other files");
    refuse(&render(s, &t, &[]), "t", "train output", "render into a model");
    let e_out = base.path().join("seq");
    let export = |out: &Path| bin().args(["export", "--model", m, "--frames", "all", "--out"]).arg(out).output().unwrap();
    assert!(export(&e_out).status.success());
    assert!(export(&e_out).status.success(), "exporting again into its own folder");
    refuse(&export(&r_out), "renders", "render output", "export into a folder of renders");
    refuse(&export(&docs), "docs", "holds no run", "export into a folder of other files");
    std::fs::write(scene.join(".unifusion.lock"), "1").unwrap();
    let p = bin().args(["prepare", "--reference", "none", "--scene", s]).output().unwrap();
    refuse(&p, "s", "process 1", "a second prepare of one scene");
    std::fs::remove_file(scene.join(".unifusion.lock")).unwrap();
    assert!(train(&other, &["--force"]).status.success());
    println!("output-ownership refusals checked: {}", refused.get());
}

#[test]
fn alignment_sizes_are_bounded() {
    let base = base_scene();
    let scene = base.path().join("s");
    let cfg = base.path().join("a.toml");
    for (text, word) in [
        ("hidden = [100000]\n", "hidden"),
        ("grid_channels = 1000000\n", "grid_channels"),
        ("depth_bins = 1000000000\n", "depth_bins"),
        ("grid_levels = [1e9]\n", "grid level"),
        ("rank = 1000000000\n", "rank"),
        ("target_extent = 0.0\n", "target_extent"),
    ] {
        std::fs::write(&cfg, text).unwrap();
        let out = bin()
            .arg("align")
            .arg("--scene")
            .arg(&scene)
            .args(["--iters", "2", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(base.path().join("o"))
            .output()
            .unwrap();
        assert_one_line_error(&out, "a.toml", word, text);
    }
    let out = bin()
        .arg("align")
        .arg("--scene")
        .arg(&scene)
        .args(["--iters", "2", "--rank", "1000000000", "--out"])
        .arg(base.path().join("o"))
        .output()
        .unwrap();
    assert_one_line_error(&out, "", "rank", "--rank 10^9");
}

#[test]
fn a_camera_without_a_fit_is_named_with_the_file_at_fault() {
    // cam00's prior zero in every frame, then (prior restored) its reference depth zero.
    let base = base_scene();
    let good = base.path().join("s");
    let frames: Vec<PathBuf> = std::fs::read_dir(good.join("mono/cam00")).unwrap().flatten().map(|e| e.path()).collect();
    let shape = |p: &Path| {
        use ndarray_npy::ReadNpyExt;
        let a = ndarray::Array2::<f32>::read_npy(std::fs::File::open(p).unwrap()).unwrap();
        (a.nrows(), a.ncols())
    };
    for (name, dir, file, word) in [
        ("zero prior", "mono/cam00", "mono/cam00/00000.npy", "nowhere positive"),
        ("zero reference", "reference/cam00", "reference/cam00/00000.npy", "no usable pixel"),
    ] {
        let s = base.path().join(name.replace(' ', "_"));
        copy_dir(&good, &s);
        for e in std::fs::read_dir(s.join(dir)).unwrap().flatten() {
            let p = e.path();
            if p.file_name().unwrap().to_string_lossy().ends_with(".npy") && !p.to_string_lossy().ends_with(".conf.npy") {
                let (h, w) = shape(&p);
                write_npy_f32(&p, h, w, |_| 0.0);
            }
        }
        let out = bin()
            .arg("align")
            .arg("--scene")
            .arg(&s)
            .args(["--iters", "2", "--out"])
            .arg(base.path().join(format!("o_{}", name.replace(' ', "_"))))
            .output()
            .unwrap();
        assert_one_line_error(&out, file, word, name);
        assert!(!frames.is_empty());
    }
}

#[test]
fn same_named_images_in_different_folders_stay_apart() {
    let d = tempfile::tempdir().unwrap();
    // COLMAP: a/r.png and b/r.png, two poses.
    let sp = d.path().join("sparse");
    std::fs::create_dir_all(&sp).unwrap();
    std::fs::write(sp.join("cameras.txt"), "1 PINHOLE 40 30 50 50 20 15\n").unwrap();
    std::fs::write(sp.join("images.txt"), "1 1 0 0 0 0 0 4 1 a/r.png\n\n2 1 0 0 0 1 0 4 1 b/r.png\n\n").unwrap();
    let imgs = d.path().join("images");
    for sub in ["a", "b"] {
        uf_io::RgbImage::new(40, 30).write(&imgs.join(sub).join("r.png")).unwrap();
    }
    let out = d.path().join("colmap_scene");
    let r = bin().args(["import", "--colmap"]).arg(&sp).arg("--images").arg(&imgs).arg("--out").arg(&out).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let names: Vec<String> = uf_io::Scene::open(&out).unwrap().cameras.iter().map(|c| c.name.clone()).collect();
    assert_eq!(names, ["a_r", "b_r"]);
    // The same model written without POINTS2D lines keeps both images.
    std::fs::write(sp.join("images.txt"), "1 1 0 0 0 0 0 4 1 a/r.png\n2 1 0 0 0 1 0 4 1 b/r.png\n").unwrap();
    let out = d.path().join("colmap_no_points");
    let r = bin().args(["import", "--colmap"]).arg(&sp).arg("--images").arg(&imgs).arg("--out").arg(&out).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(uf_io::Scene::open(&out).unwrap().cameras.len(), 2, "images.txt without POINTS2D lines lost an image");
    // A COLMAP image name that leaves --images.
    std::fs::write(sp.join("images.txt"), "1 1 0 0 0 0 0 4 1 ../x.png\n\n2 1 0 0 0 1 0 4 1 b/r.png\n\n").unwrap();
    let r = bin().args(["import", "--colmap"]).arg(&sp).arg("--images").arg(&imgs).arg("--out").arg(d.path().join("o3")).output().unwrap();
    assert_one_line_error(&r, "sparse", "leaves the image folder", "COLMAP name with ..");
    // nerfstudio: x/r_0.png, y/r_0.png, z/r_0.png.
    let ns = d.path().join("ns");
    let mut frames = Vec::new();
    for (k, sub) in ["x", "y", "z"].iter().enumerate() {
        uf_io::RgbImage::new(40, 30).write(&ns.join(sub).join("r_0.png")).unwrap();
        frames.push(serde_json::json!({"file_path": format!("{sub}/r_0.png"), "transform_matrix": [[1, 0, 0, k], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]}));
    }
    std::fs::write(ns.join("transforms.json"), serde_json::json!({"camera_angle_x": 0.7, "frames": frames}).to_string()).unwrap();
    let out = d.path().join("ns_scene");
    let r = bin().args(["import", "--nerfstudio"]).arg(ns.join("transforms.json")).arg("--out").arg(&out).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(uf_io::Scene::open(&out).unwrap().cameras.len(), 3, "a view was dropped");
}
