//! Importers on the real captures in ../shared/data/real (see its README).

use std::path::PathBuf;
use uf_geom::{DVec2, DVec3};
use uf_io::import::{self, colmap, llff, Background};
use uf_io::Scene;

fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    if p.is_dir() {
        return Some(p);
    }
    assert!(std::env::var("UNIFUSION_SKIP_SHARED").is_ok(), "../shared/data/real not found (set UNIFUSION_SKIP_SHARED=1 to skip)");
    None
}

#[test]
fn fern_colmap_binary_and_llff_poses() {
    let Some(root) = shared() else { return };
    let fern = root.join("llff_fern");
    let model = colmap::read_model(&fern.join("sparse/0")).unwrap();
    assert_eq!(model.cameras.len(), 1);
    let cam = model.cameras.values().next().unwrap();
    // The shared README calls it PINHOLE; the bytes say model id 2, SIMPLE_RADIAL (f, cx, cy, k),
    // as COLMAP's own read_write_model.py would decode it.
    assert_eq!(cam.model, "SIMPLE_RADIAL");
    assert!((cam.params[1] - 2016.0).abs() < 1e-9 && (cam.params[2] - 1512.0).abs() < 1e-9);
    assert!(cam.params[3] > 0.0 && cam.params[3] < 0.05);
    assert_eq!((cam.width, cam.height), (4032, 3024));
    assert!((cam.params[0] - 3260.5).abs() < 0.1, "{:?}", cam.params);
    assert_eq!(model.points.len(), 10_091);
    assert!(model.images.is_empty());

    let poses = llff::read_poses_bounds(&fern.join("poses_bounds.npy")).unwrap();
    assert_eq!(poses.len(), 20);
    assert!((poses[0].hwf[2] - 3260.5).abs() < 0.1);

    let d = tempfile::tempdir().unwrap();
    let rep = import::import_colmap(&fern.join("sparse/0"), &fern.join("images_8"), None, d.path(), 0, None, 1).unwrap();
    assert_eq!((rep.cameras, rep.points), (20, 10_091));
    assert!(rep.notes.iter().any(|n| n.contains("distortion")), "{:?}", rep.notes);
    let scene = Scene::open(d.path()).unwrap();
    let c0 = &scene.cameras[0];
    assert_eq!((c0.width, c0.height), (504, 378));
    // Intrinsics rescaled by 1/8 from the 4032x3024 originals.
    assert!((c0.fx - 3260.5 / 8.0).abs() < 0.05, "fx {}", c0.fx);
    // Camera centres are the poses' translations.
    for (c, p) in scene.cameras.iter().zip(&poses) {
        assert!((c.center() - p.camera_to_world.w_axis.truncate()).length() < 1e-6);
        assert!(c.pose_is_rigid(1e-4));
    }
    // The sparse points must lie in front of the cameras within LLFF's bounds and project into
    // the image: this checks the (down, right, back) -> OpenCV axis conversion.
    let pts = scene.reference_points().unwrap().unwrap();
    for (c, p) in scene.cameras.iter().zip(&poses) {
        let mut inside = 0;
        let mut in_bounds = 0;
        for q in &pts.positions {
            let w = DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64);
            if let Some((uv, z)) = c.project(w) {
                if c.contains(uv) {
                    inside += 1;
                }
                if z > 0.9 * p.bounds[0] && z < 1.1 * p.bounds[1] {
                    in_bounds += 1;
                }
            }
        }
        let n = pts.positions.len() as f64;
        assert!(inside as f64 > 0.7 * n, "{}: only {inside} points project inside", c.name);
        assert!(in_bounds as f64 > 0.95 * n, "{}: only {in_bounds} points within bounds", c.name);
    }
}

#[test]
fn lego_transforms_train_and_test() {
    let Some(root) = shared() else { return };
    let lego = root.join("nerf_synthetic_lego_200");
    let d = tempfile::tempdir().unwrap();
    let rep = import::import_nerfstudio(&lego.join("transforms_train.json"), d.path(), Background::White, 1).unwrap();
    assert_eq!(rep.cameras, 125);
    let scene = Scene::open(d.path()).unwrap();
    assert_eq!(scene.train_indices().len(), 100);
    assert_eq!(scene.split_indices(uf_geom::Split::Test).len(), 25);
    let c = &scene.cameras[0];
    let fx = 100.0 / (0.5f64 * 0.6911112070083618).tan();
    assert!((c.fx - fx).abs() < 1e-6 && (c.cx - 100.0).abs() < 1e-12);
    // r_0's camera centre, straight from the file's last column.
    assert!((c.center() - DVec3::new(-0.05379832163453102, 3.845470428466797, 1.2080823183059692)).length() < 1e-9);
    // Every camera looks at the object at the origin: it projects near the image centre with
    // positive depth (OpenGL -> OpenCV conversion).
    for c in &scene.cameras {
        let (uv, z) = c.project(DVec3::ZERO).expect("origin in front");
        assert!(z > 2.0 && (uv - DVec2::new(100.0, 100.0)).length() < 20.0, "{} {uv:?}", c.name);
    }
    assert!(!scene.has_mono());
    assert!(scene.require_mono().unwrap_err().to_string().contains("mono"));
    // RGBA flattened onto white: the corner is background.
    let im = scene.image(0, 0).unwrap();
    assert!(im.get(0, 0).iter().all(|&v| v > 0.99));
    // The alpha is kept beside it (for training over other backgrounds), equal to the
    // source's to 8-bit rounding, with the colour it was flattened onto.
    let (alpha, bg) = scene.alpha(0, 0).unwrap().expect("an RGBA source keeps its alpha");
    assert_eq!(bg, [1.0; 3]);
    let src = image::open(lego.join("train/r_0.png")).unwrap().to_rgba8();
    let mut covered = 0;
    for (i, p) in src.pixels().enumerate() {
        assert!((alpha[i] - p[3] as f32 / 255.0).abs() <= 0.5 / 255.0 + 1e-6, "pixel {i}");
        covered += (p[3] == 255) as usize;
    }
    assert!(covered > 2000 && covered < 30000, "{covered} opaque pixels");
    // --downscale 2: 100x100, intrinsics halved, pixels the 2x2 means (area filter).
    let d2 = tempfile::tempdir().unwrap();
    import::import_nerfstudio(&lego.join("transforms_train.json"), d2.path(), Background::White, 2).unwrap();
    let s2 = Scene::open(d2.path()).unwrap();
    let c2 = &s2.cameras[0];
    assert_eq!((c2.width, c2.height), (100, 100));
    assert!((c2.fx - c.fx / 2.0).abs() < 1e-9 && (c2.cx - 50.0).abs() < 1e-12);
    let (full, half) = (scene.image(0, 0).unwrap(), s2.image(0, 0).unwrap());
    let (mut err, mut n) = (0.0f64, 0);
    for y in 0..100 {
        for x in 0..100 {
            for ch in 0..3 {
                let m: f32 =
                    [(0, 0), (1, 0), (0, 1), (1, 1)].iter().map(|&(dx, dy)| full.get(2 * x + dx, 2 * y + dy)[ch]).sum::<f32>() / 4.0;
                err += (m - half.get(x, y)[ch]).abs() as f64;
                n += 1;
            }
        }
    }
    assert!(err / (n as f64) < 0.01, "mean |2x2 mean - downscaled| = {}", err / n as f64);
}

#[test]
fn colmap_text_round_trip_of_a_hand_written_model() {
    let d = tempfile::tempdir().unwrap();
    let sp = d.path().join("sparse");
    std::fs::create_dir_all(&sp).unwrap();
    std::fs::write(sp.join("cameras.txt"), "# c\n1 SIMPLE_RADIAL 40 30 35.0 20.0 15.0 0.01\n2 PINHOLE 40 30 30 31 19 14\n").unwrap();
    // Camera 1 at the origin looking down +z; camera 2 translated: t = -R c with R = I, c = (1,0,0).
    std::fs::write(sp.join("images.txt"), "1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 -1 0 0 2 b.png\n1.0 2.0 -1\n").unwrap();
    std::fs::write(sp.join("points3D.txt"), "1 0.0 0.0 5.0 255 0 0 0.5 1 0 2 0\n").unwrap();
    let imgs = d.path().join("images");
    for n in ["a.png", "b.png"] {
        uf_io::RgbImage::new(40, 30).write(&imgs.join(n)).unwrap();
    }
    let out = d.path().join("scene");
    let rep = import::import_colmap(&sp, &imgs, None, &out, 0, None, 1).unwrap();
    assert!(rep.notes.iter().any(|n| n.contains("SIMPLE_RADIAL") && n.contains("0.01")), "{:?}", rep.notes);
    assert!(rep.notes.iter().any(|n| n.contains("distortion")));
    let s = Scene::open(&out).unwrap();
    assert!((s.cameras[1].center() - DVec3::new(1.0, 0.0, 0.0)).length() < 1e-12);
    assert_eq!((s.cameras[1].fx, s.cameras[1].fy), (30.0, 31.0));
    let (uv, z) = s.cameras[0].project(DVec3::new(0.0, 0.0, 5.0)).unwrap();
    assert!((uv - DVec2::new(20.0, 15.0)).length() < 1e-12 && (z - 5.0).abs() < 1e-12);
    // An unknown model is reported with its name, a wrong parameter count with the model's.
    std::fs::write(sp.join("cameras.txt"), "1 KANNALA 40 30 1 1 1 1 0 0 0 0\n2 PINHOLE 40 30 30 31 19 14\n").unwrap();
    let e = import::import_colmap(&sp, &imgs, None, &d.path().join("s2"), 0, None, 1).unwrap_err().to_string();
    assert!(e.contains("KANNALA") && e.contains("cameras.txt"), "{e}");
}

#[test]
fn corrupt_colmap_binary_is_an_error_not_a_panic() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("cameras.bin");
    std::fs::write(&p, [5u8, 0, 0, 0, 0, 0, 0, 0, 1, 0]).unwrap();
    let e = colmap::read_cameras_bin(&p).unwrap_err().to_string();
    assert!(e.contains("cameras.bin"), "{e}");
    std::fs::write(&p, u64::MAX.to_le_bytes()).unwrap();
    assert!(colmap::read_cameras_bin(&p).unwrap_err().to_string().contains("exceeds"));
}

#[test]
fn transforms_without_frames_is_an_error() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("transforms.json");
    std::fs::write(&p, r#"{"camera_angle_x": 0.7}"#).unwrap();
    let e = import::import_nerfstudio(&p, &d.path().join("o"), Background::White, 1).unwrap_err().to_string();
    assert!(e.contains("transforms.json") && e.contains("frames"), "{e}");
}

#[test]
fn timed_nerfstudio_frames_become_synchronised_cameras() {
    let d = tempfile::tempdir().unwrap();
    let mut frames = Vec::new();
    for (ci, x) in [0.0, 2.0].iter().enumerate() {
        for (ti, t) in [0.0, 0.5, 1.0].iter().enumerate() {
            let name = format!("c{ci}_t{ti}.png");
            uf_io::RgbImage::new(8, 6).write(&d.path().join(&name)).unwrap();
            frames.push(serde_json::json!({"file_path": name, "time": t, "transform_matrix": [[1, 0, 0, x], [0, 1, 0, 0], [0, 0, 1, 3], [0, 0, 0, 1]]}));
        }
    }
    let tj = d.path().join("transforms.json");
    std::fs::write(
        &tj,
        serde_json::json!({"fl_x": 10.0, "fl_y": 11.0, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6, "frames": frames}).to_string(),
    )
    .unwrap();
    let out = d.path().join("scene");
    let rep = import::import_nerfstudio(&tj, &out, Background::Black, 1).unwrap();
    assert_eq!((rep.cameras, rep.frames), (2, 3));
    let s = Scene::open(&out).unwrap();
    assert_eq!((s.cameras[0].fx, s.cameras[0].fy, s.cameras[0].cx), (10.0, 11.0, 4.0));
    assert!((s.cameras[1].center() - DVec3::new(2.0, 0.0, 3.0)).length() < 1e-12);
    // OpenGL looks down -z: the camera's forward axis is world -z after conversion.
    let fwd = s.cameras[0].rotation() * DVec3::Z;
    assert!((fwd - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
    // Missing one (camera, time) image: not synchronised, a clear error.
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&tj).unwrap()).unwrap();
    v["frames"].as_array_mut().unwrap().pop();
    std::fs::write(&tj, v.to_string()).unwrap();
    let e = import::import_nerfstudio(&tj, &d.path().join("s2"), Background::Black, 1).unwrap_err().to_string();
    assert!(e.contains("synchronised"), "{e}");
}

#[test]
fn panoptic_d3dgs_capture_imports_with_a_test_ring_and_masks() {
    let Some(root) = shared() else { return };
    let src = root.join("panoptic_basketball");
    let d = tempfile::tempdir().unwrap();
    let frames = import::d3dgs::FrameRange::parse("0:6:2").unwrap();
    let rep = import::import_d3dgs(&src, d.path(), frames, 2).unwrap();
    assert_eq!((rep.cameras, rep.frames), (8, 3));
    let scene = Scene::open(d.path()).unwrap();
    assert_eq!(scene.train_indices().len(), 4);
    assert_eq!(scene.split_indices(uf_geom::Split::Test).len(), 4);
    let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["cam16", "cam29", "cam26", "cam3", "cam8", "cam13", "cam12", "cam1"]);
    let c = &scene.cameras[0];
    assert_eq!((c.width, c.height), (320, 180));
    // The dome's cameras look at its centre: the optical axes meet within a metre or so of
    // one another (world units of the capture), and each sees the others' focus in front of it.
    let focus = uf_geom::axes_focus(&scene.cameras).expect("a ring of cameras has a focus");
    for cam in &scene.cameras {
        let (p, _) = cam.project(focus).expect("the focus projects into every camera");
        assert!(p.x > 0.0 && p.x < cam.width as f64 && p.y > 0.0 && p.y < cam.height as f64, "{}: focus at {p:?}", cam.name);
    }
    // Foreground masks: the players cover a small, non-empty part of every image.
    for ci in 0..scene.cameras.len() {
        let m = scene.gt_mask(ci, 1).unwrap().expect("mask imported");
        let frac = m.iter().filter(|&&v| v).count() as f64 / m.len() as f64;
        assert!(frac > 0.001 && frac < 0.3, "camera {ci}: mask covers {frac}");
    }
    // Bad selections are one-line errors naming the file.
    let e = import::import_d3dgs(&src, d.path(), import::d3dgs::FrameRange::parse("500:600").unwrap(), 1).unwrap_err().to_string();
    assert!(e.contains("train_meta.json") && e.contains("no frame"), "{e}");
}
