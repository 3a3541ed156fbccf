//! `unifusion export --frames` (issue 21): the per-frame PLY sequence re-imports through the
//! project's own PLY reader and renders as `render --model` does at each frame; `--mesh` meshes
//! (TSDF fusion of rendered depth) of a synth scene lie close to the ground-truth geometry.

mod common;

use common::{psnr, rgb, run_ok, trained_tiny};
use std::path::Path;

/// World points of every valid ground-truth depth pixel of the training cameras at frame f.
fn gt_points(scene: &Path, f: usize) -> Vec<[f64; 3]> {
    let s = uf_io::Scene::open(scene).unwrap();
    let mut out = Vec::new();
    for c in s.train_indices() {
        let cam = &s.cameras[c];
        let g = s.gt_depth(c, f).unwrap().unwrap();
        for ((y, x), &z) in g.indexed_iter() {
            if z > 0.0 {
                out.push(cam.unproject_pixel(x, y, z as f64).to_array());
            }
        }
    }
    out
}

/// Mean nearest-neighbour distance from each of `a` to `b` (k-d tree).
fn mean_nn(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    use kiddo::{KdTree, SquaredEuclidean};
    let mut t: KdTree<f64, 3> = KdTree::new();
    for (i, p) in b.iter().enumerate() {
        t.add(p, i as u64);
    }
    a.iter().map(|p| t.nearest_one::<SquaredEuclidean>(p).distance.sqrt()).sum::<f64>() / a.len() as f64
}

#[test]
fn ply_sequence_renders_as_the_model_and_meshes_match_the_geometry() {
    let d = tempfile::tempdir().unwrap();
    let (scene, model) = trained_tiny(d.path(), 3, 400);
    let s = scene.to_str().unwrap();
    let seq = d.path().join("seq");
    let m = model.to_str().unwrap();
    let msg = run_ok(&["export", "--model", m, "--frames", "all", "--mesh", "--scene", s, "--out", seq.to_str().unwrap()]);
    assert!(msg.contains("wrote 3 frames"), "{msg}");
    let sc = uf_io::Scene::open(&scene).unwrap();
    let cam0 = sc.cameras[sc.train_indices()[0]].clone();
    let cj = d.path().join("cam.json");
    std::fs::write(&cj, serde_json::to_string(&uf_io::scene::CameraJson::from_camera(&cam0)).unwrap()).unwrap();
    let renders = d.path().join("renders");
    run_ok(&["render", "--model", m, "--scene", s, "--split", "train", "--out", renders.to_str().unwrap()]);
    // `--background` takes r,g,b as `eval` does; render.json records it; a bad colour is one line.
    let tinted = d.path().join("tinted");
    run_ok(&["render", "--model", m, "--scene", s, "--split", "train", "--background", "0.25,0.5,0.75", "--out", tinted.to_str().unwrap()]);
    let info: uf_io::layout::RenderInfo = serde_json::from_str(&std::fs::read_to_string(tinted.join("render.json")).unwrap()).unwrap();
    assert_eq!(info.background, [0.25, 0.5, 0.75]);
    let bad = common::bin()
        .args(["render", "--model", m, "--scene", s, "--background", "pink", "--out"])
        .arg(d.path().join("pink"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("--background pink") && err.trim().lines().count() == 1, "{err}");
    let extent = uf_geom::scene_extent(&sc.cameras).0;
    for f in 0..3 {
        // The frame's PLY, read back by the project's reader, rendered from a training camera.
        let ply = seq.join(format!("{f:05}.ply"));
        let g = uf_splat::Gaussians::read_ply(&ply).unwrap();
        assert!(g.len() > 100, "frame {f}: {} splats", g.len());
        let out = d.path().join(format!("ply{f}"));
        run_ok(&[
            "render",
            "--ply",
            ply.to_str().unwrap(),
            "--camera",
            cj.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--background",
            "black",
        ]);
        let psnr = psnr(&rgb(&out.join("rgb.png")), &rgb(&renders.join(&cam0.name).join(format!("{f:05}.png"))));
        eprintln!("frame {f}: exported PLY vs render --model {psnr:.1} dB");
        // Equal up to the PLY's f32 parameters and 8-bit output.
        assert!(psnr > 45.0, "frame {f}: {psnr:.1} dB");
        // The mesh against the ground-truth surface seen by the training cameras.
        let mesh = uf_io::ply::read_vertices(&seq.join("mesh").join(format!("{f:05}.ply"))).unwrap();
        let (x, y, z) = (mesh.column("x").unwrap(), mesh.column("y").unwrap(), mesh.column("z").unwrap());
        let mv: Vec<[f64; 3]> = (0..x.len()).map(|i| [x[i] as f64, y[i] as f64, z[i] as f64]).collect();
        assert!(mv.len() > 500, "frame {f}: {} mesh vertices", mv.len());
        let gt = gt_points(&scene, f);
        let (acc, comp) = (mean_nn(&mv, &gt), mean_nn(&gt, &mv));
        let chamfer = 0.5 * (acc + comp);
        eprintln!("frame {f}: mesh accuracy {acc:.4}, completeness {comp:.4}, Chamfer {chamfer:.4} (extent {extent:.2})");
        assert!(chamfer < 0.02 * extent, "frame {f}: Chamfer {chamfer:.4} against extent {extent:.2}");
    }
}
