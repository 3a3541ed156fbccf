//! Distorted cameras against OpenCV (issue 19): a synth scene's pinhole images are distorted by
//! OpenCV (`opencv-python-headless`, installed by .ci/run) with known radial-tangential,
//! rational and fisheye coefficients and written as a COLMAP text model; `unifusion import
//! --colmap` must undistort them back to the original pinhole images. The lens formulas are
//! also compared point by point with `cv2.projectPoints` / `cv2.fisheye.projectPoints`.

mod common;

use common::run_ok;
use std::path::Path;
use std::process::Command;

/// OpenCV side: distorts every training image of `scene` for each model into `out/<model>/`
/// (images/, sparse/cameras.txt + images.txt, valid.npy, points.json).
const SCRIPT: &str = r#"
import json, sys, os
import numpy as np, cv2
scene, out = sys.argv[1], sys.argv[2]
sj = json.load(open(os.path.join(scene, "scene.json")))
models = {
    "OPENCV": np.array([-0.25, 0.08, 0.001, -0.0015]),
    "FULL_OPENCV": np.array([-0.2, 0.05, 0.0005, -0.0008, 0.01, 0.1, 0.02, 0.005]),
    "OPENCV_FISHEYE": np.array([0.05, -0.02, 0.003, -0.001]),
}
crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
for name, D in models.items():
    root = os.path.join(out, name)
    os.makedirs(os.path.join(root, "images"), exist_ok=True)
    os.makedirs(os.path.join(root, "sparse"), exist_ok=True)
    cams, ims, pts = [], [], {}
    for i, c in enumerate([c for c in sj["cameras"] if c["split"] == "train"]):
        w, h = c["width"], c["height"]
        # COLMAP / scene pixel centres are at +0.5, OpenCV's at integers.
        K = np.array([[c["fx"], 0, c["cx"] - 0.5], [0, c["fy"], c["cy"] - 0.5], [0, 0, 1.0]])
        img = cv2.imread(os.path.join(scene, "images", c["name"], "00000.png"), cv2.IMREAD_COLOR)
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        grid = np.stack([xs.ravel(), ys.ravel()], -1).reshape(-1, 1, 2)
        # Each distorted pixel shows the pinhole image where OpenCV's inverse model sends it.
        if name == "OPENCV_FISHEYE":
            und = cv2.fisheye.undistortPoints(grid, K, D, None, None, None, crit)
        else:
            und = cv2.undistortPoints(grid, K, D, None, None, None, crit)
        und = und.reshape(-1, 2)
        mx = (K[0, 0] * und[:, 0] + K[0, 2]).reshape(h, w).astype(np.float32)
        my = (K[1, 1] * und[:, 1] + K[1, 2]).reshape(h, w).astype(np.float32)
        dist = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        cv2.imwrite(os.path.join(root, "images", c["name"] + ".png"), dist)
        # Pinhole pixels that OpenCV's forward model puts well inside the distorted image and
        # that lie well inside the pinhole image: where the round trip can be exact.
        nrm = np.stack([(xs.ravel() - K[0, 2]) / K[0, 0], (ys.ravel() - K[1, 2]) / K[1, 1], np.ones(w * h)], -1)
        if name == "OPENCV_FISHEYE":
            q, _ = cv2.fisheye.projectPoints(nrm.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        else:
            q, _ = cv2.projectPoints(nrm, np.zeros(3), np.zeros(3), K, D)
        q = q.reshape(-1, 2)
        m = 3
        valid = (q[:, 0] > m) & (q[:, 1] > m) & (q[:, 0] < w - 1 - m) & (q[:, 1] < h - 1 - m)
        valid &= (xs.ravel() > m) & (ys.ravel() > m) & (xs.ravel() < w - 1 - m) & (ys.ravel() < h - 1 - m)
        np.save(os.path.join(root, c["name"] + ".valid.npy"), valid.reshape(h, w).astype(np.uint8))
        # Point check: normalised points and where OpenCV projects them (+0.5: COLMAP pixels).
        sel = np.arange(0, w * h, 97)
        pts[c["name"]] = {"xy": nrm[sel, :2].tolist(), "uv": (q[sel] + 0.5).tolist()}
        params = [c["fx"], c["fy"], c["cx"], c["cy"]] + D.tolist()
        cams.append(f"{i + 1} {name} {w} {h} " + " ".join(repr(float(p)) for p in params))
        c2w = np.array(c["camera_to_world"])
        R = c2w[:3, :3].T
        t = -R @ c2w[:3, 3]
        rv, _ = cv2.Rodrigues(R)
        th = float(np.linalg.norm(rv))
        ax = rv.ravel() / th if th > 0 else np.zeros(3)
        qv = [np.cos(th / 2)] + (ax * np.sin(th / 2)).tolist()
        ims.append(f"{i + 1} " + " ".join(repr(float(v)) for v in qv + t.tolist()) + f" {i + 1} {c['name']}.png\n")
    open(os.path.join(root, "sparse", "cameras.txt"), "w").write("\n".join(cams) + "\n")
    open(os.path.join(root, "sparse", "images.txt"), "w").write("\n".join(ims))
    open(os.path.join(root, "sparse", "points3D.txt"), "w").write("")
    json.dump(pts, open(os.path.join(root, "points.json"), "w"))
"#;

fn read_rgb(p: &Path) -> (usize, usize, Vec<f64>) {
    let im = image::open(p).unwrap().to_rgb8();
    (im.width() as usize, im.height() as usize, im.as_raw().iter().map(|&v| v as f64 / 255.0).collect())
}

#[test]
fn opencv_distorted_images_import_back_to_the_pinhole_originals() {
    if Command::new("python3").args(["-c", "import cv2"]).status().map(|s| !s.success()).unwrap_or(true) {
        assert!(
            std::env::var("UNIFUSION_SKIP_OPENCV").is_ok(),
            "python3 with cv2 not found (pip install opencv-python-headless, or set UNIFUSION_SKIP_OPENCV=1)"
        );
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("synth");
    let s = scene.to_str().unwrap();
    run_ok(&["synth", "--preset", "tiny", "--frames", "1", "--width", "240", "--height", "180", "--out", s]);
    let py = Command::new("python3").args(["-c", SCRIPT, s, d.path().to_str().unwrap()]).output().unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    let sj: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(scene.join("scene.json")).unwrap()).unwrap();
    let train: Vec<&serde_json::Value> = sj["cameras"].as_array().unwrap().iter().filter(|c| c["split"] == "train").collect();
    for model in ["OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE"] {
        let root = d.path().join(model);
        // The lens formulas: our distortion of OpenCV's normalised points lands where OpenCV
        // projects them.
        let pts: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root.join("points.json")).unwrap()).unwrap();
        let cams = std::fs::read_to_string(root.join("sparse/cameras.txt")).unwrap();
        let mut worst = 0.0f64;
        for (line, c) in cams.lines().zip(&train) {
            let p: Vec<f64> = line.split_whitespace().skip(4).map(|v| v.parse().unwrap()).collect();
            let k = uf_geom::lens::Intrinsics::from_colmap(model, &p).unwrap();
            let e = &pts[c["name"].as_str().unwrap()];
            for (xy, uv) in e["xy"].as_array().unwrap().iter().zip(e["uv"].as_array().unwrap()) {
                let (x, y) = (xy[0].as_f64().unwrap(), xy[1].as_f64().unwrap());
                let (xd, yd) = k.lens.distort(x, y);
                let (u, v) = (k.fx * xd + k.cx, k.fy * yd + k.cy);
                worst = worst.max((u - uv[0].as_f64().unwrap()).abs().max((v - uv[1].as_f64().unwrap()).abs()));
            }
        }
        assert!(worst < 1e-6, "{model}: lens formula differs from OpenCV by {worst} px");
        // The images: undistorted at import, equal to the originals inside the valid region
        // up to two bilinear resamplings (OpenCV's distortion, then ours back).
        let out = root.join("scene");
        let msg = run_ok(&[
            "import",
            "--colmap",
            root.join("sparse").to_str().unwrap(),
            "--images",
            root.join("images").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(msg.contains(&format!("{model} distortion removed")), "{msg}");
        let (mut se, mut n) = (0.0, 0usize);
        for c in &train {
            let name = c["name"].as_str().unwrap();
            let (w, h, a) = read_rgb(&out.join("images").join(name).join("00000.png"));
            let (_, _, b) = read_rgb(&scene.join("images").join(name).join("00000.png"));
            assert_eq!((w, h), (c["width"].as_u64().unwrap() as usize, c["height"].as_u64().unwrap() as usize));
            let valid: ndarray::Array2<u8> = ndarray_npy::read_npy(root.join(format!("{name}.valid.npy"))).unwrap();
            for (i, &v) in valid.iter().enumerate() {
                if v == 1 {
                    se += (0..3).map(|ch| (a[3 * i + ch] - b[3 * i + ch]).powi(2)).sum::<f64>() / 3.0;
                    n += 1;
                }
            }
        }
        let psnr = -10.0 * (se / n as f64).log10();
        eprintln!("{model}: undistorted vs original PSNR {psnr:.2} dB over {n} valid pixels; lens formula within {worst:.1e} px of OpenCV");
        assert!(n > 10_000, "{model}: {n} valid pixels");
        // 35.3-35.5 dB when right; a half-pixel convention error scores ~32 dB (measured by
        // shifting the source column by 0.5), a dropped distortion far less.
        assert!(psnr > 34.0, "{model}: PSNR {psnr:.2} dB");
    }
}
