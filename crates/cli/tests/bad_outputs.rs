//! The hostile-output suite: outputs aimed at inputs, failed checkpoint writes, checkpoints of
//! another scene or kind, output directories of another run, oversized alignments, and inputs
//! that look alike. Every refusal is one line naming the file, and leaves the inputs as they were;
//! every run is capped as in bad_input.rs (`common::hostile`).

mod common;

use common::hostile::*;
use std::path::{Path, PathBuf};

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
    let resume_train = || {
        bin()
            .args(["train", "--depth", "none", "--iters", "2", "--resume", "--force", "--scene"])
            .arg(&scene)
            .arg("--out")
            .arg(&t_out)
            .output()
            .unwrap()
    };
    let other_fp = uf_io::Scene::open(&other).unwrap().fingerprint();
    uf_io::checkpoint::save(&t_out.join("checkpoint.bin"), uf_io::checkpoint::Kind::Train, other_fp, &0u32).unwrap();
    assert_one_line_error(&resume_train(), "checkpoint.bin", "another scene", "train checkpoint of another scene");
    let fp = uf_io::Scene::open(&scene).unwrap().fingerprint();
    uf_io::checkpoint::save(&t_out.join("checkpoint.bin"), uf_io::checkpoint::Kind::Align, fp, &0u32).unwrap();
    assert_one_line_error(&resume_train(), "checkpoint.bin", "alignment", "align checkpoint given to train");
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
