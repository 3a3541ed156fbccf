//! Video import (issue 19) on videos that ffmpeg encodes from a synth scene: frames, their
//! order and the synchronisation across cameras survive decoding within codec error, for
//! `--videos` with a calibration file and for the Neural 3D Video layout; a missing ffmpeg is
//! named in the error.

mod common;

use common::{bin, psnr, rgb, run_ok};
use std::path::Path;
use std::process::Command;

fn have_ffmpeg() -> bool {
    let ok = Command::new("ffmpeg").arg("-version").output().map(|o| o.status.success()).unwrap_or(false);
    if !ok {
        assert!(std::env::var("UNIFUSION_SKIP_FFMPEG").is_ok(), "ffmpeg not found (apt install ffmpeg, or set UNIFUSION_SKIP_FFMPEG=1)");
    }
    ok
}

/// Encodes `images/<cam>/%05d.png` of a scene as `<dir>/<name>.mp4` (H.264, 4:4:4, near-lossless).
fn encode(scene: &Path, cam: &str, dir: &Path, name: &str) {
    std::fs::create_dir_all(dir).unwrap();
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "24", "-start_number", "0", "-i"])
        .arg(scene.join("images").join(cam).join("%05d.png"))
        .args(["-c:v", "libx264", "-crf", "8", "-pix_fmt", "yuv444p"])
        .arg(dir.join(format!("{name}.mp4")))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Every imported frame f of every camera equals the scene's frame `src[f]` within codec
/// error and is farther from the neighbouring source frames (order and synchronisation).
fn check_frames(orig: &Path, names: &[(String, String)], imported: &Path, src: &[usize]) {
    let n_orig = std::fs::read_dir(orig.join("images").join(&names[0].0)).unwrap().count();
    let mut worst = f64::INFINITY;
    for (o_name, i_name) in names {
        for (f, &sf) in src.iter().enumerate() {
            let im = rgb(&imported.join("images").join(i_name).join(format!("{f:05}.png")));
            let own = psnr(&im, &rgb(&orig.join("images").join(o_name).join(format!("{sf:05}.png"))));
            worst = worst.min(own);
            assert!(own > 35.0, "{i_name} frame {f}: {own:.1} dB against its source frame {sf}");
            for nb in [sf.wrapping_sub(1), sf + 1] {
                if nb < n_orig {
                    let other = psnr(&im, &rgb(&orig.join("images").join(o_name).join(format!("{nb:05}.png"))));
                    assert!(own > other + 3.0, "{i_name} frame {f}: {own:.1} dB vs {other:.1} dB for source frame {nb}");
                }
            }
        }
    }
    eprintln!("worst decoded frame: {worst:.1} dB against its source");
}

#[test]
fn videos_and_n3dv_import_with_exact_frames_order_and_sync() {
    if !have_ffmpeg() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("synth");
    run_ok(&["synth", "--preset", "tiny", "--frames", "6", "--width", "96", "--height", "72", "--out", scene.to_str().unwrap()]);
    let sj: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(scene.join("scene.json")).unwrap()).unwrap();
    let cams: Vec<serde_json::Value> = sj["cameras"].as_array().unwrap().clone();
    let videos = d.path().join("videos");
    for c in &cams {
        let n = c["name"].as_str().unwrap();
        encode(&scene, n, &videos, n);
    }
    let pairs: Vec<(String, String)> =
        cams.iter().map(|c| (c["name"].as_str().unwrap().to_string(), c["name"].as_str().unwrap().to_string())).collect();

    // --videos with the scene's own scene.json as the calibration.
    let out = d.path().join("from_videos");
    let (v, cal, o) = (videos.to_str().unwrap(), scene.join("scene.json"), out.to_str().unwrap());
    let msg = run_ok(&["import", "--videos", v, "--cameras", cal.to_str().unwrap(), "--out", o]);
    assert!(msg.contains(&format!("{} cameras", cams.len())) && msg.contains("6 frame"), "{msg}");
    check_frames(&scene, &pairs, &out, &[0, 1, 2, 3, 4, 5]);
    let sj2: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    for (a, b) in cams.iter().zip(sj2["cameras"].as_array().unwrap()) {
        for k in ["name", "split", "width", "height", "fx", "fy", "cx", "cy", "camera_to_world"] {
            assert_eq!(a[k], b[k], "{k}");
        }
    }
    // A frame range.
    let out2 = d.path().join("range");
    run_ok(&["import", "--videos", v, "--cameras", cal.to_str().unwrap(), "--frames", "1:5:2", "--out", out2.to_str().unwrap()]);
    check_frames(&scene, &pairs, &out2, &[1, 3]);
    assert!(!out2.join("images").join(&pairs[0].0).join("00002.png").exists());
    // --downscale 2 halves the images and intrinsics.
    let out3 = d.path().join("half");
    run_ok(&[
        "import",
        "--videos",
        v,
        "--cameras",
        cal.to_str().unwrap(),
        "--downscale",
        "2",
        "--frames",
        "0:1",
        "--out",
        out3.to_str().unwrap(),
    ]);
    let s3: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out3.join("scene.json")).unwrap()).unwrap();
    assert_eq!((s3["cameras"][0]["width"].as_u64(), s3["cameras"][0]["height"].as_u64()), (Some(48), Some(36)));
    assert!((s3["cameras"][0]["fx"].as_f64().unwrap() - cams[0]["fx"].as_f64().unwrap() / 2.0).abs() < 1e-9);

    // Neural 3D Video: camNN.mp4 in sorted order with LLFF poses_bounds.npy; cam00 held out.
    let n3 = d.path().join("n3dv");
    let mut rows = Vec::new();
    let mut n3_pairs = Vec::new();
    for (i, c) in cams.iter().enumerate() {
        let name = format!("cam{i:02}");
        encode(&scene, c["name"].as_str().unwrap(), &n3, &name);
        n3_pairs.push((c["name"].as_str().unwrap().to_string(), name));
        let m = &c["camera_to_world"];
        let at = |r: usize, k: usize| m[r][k].as_f64().unwrap();
        let (w, h, f) = (c["width"].as_f64().unwrap(), c["height"].as_f64().unwrap(), c["fx"].as_f64().unwrap());
        assert!((c["cx"].as_f64().unwrap() - w / 2.0).abs() < 1e-9, "the N3DV layout has a centred principal point");
        // LLFF columns: (down, right, back) = (y, x, -z) of the OpenCV camera, then t, (h, w, f).
        for r in 0..3 {
            rows.extend_from_slice(&[at(r, 1), at(r, 0), -at(r, 2), at(r, 3), [h, w, f][r]]);
        }
        rows.extend_from_slice(&[0.1, 100.0]);
    }
    let arr = ndarray::Array2::from_shape_vec((cams.len(), 17), rows).unwrap();
    ndarray_npy::write_npy(n3.join("poses_bounds.npy"), &arr).unwrap();
    let out4 = d.path().join("from_n3dv");
    run_ok(&["import", "--n3dv", n3.to_str().unwrap(), "--out", out4.to_str().unwrap()]);
    check_frames(&scene, &n3_pairs, &out4, &[0, 1, 2, 3, 4, 5]);
    let s4: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out4.join("scene.json")).unwrap()).unwrap();
    for (i, (a, b)) in cams.iter().zip(s4["cameras"].as_array().unwrap()).enumerate() {
        assert_eq!(b["split"], if i == 0 { "test" } else { "train" });
        for r in 0..3 {
            for k in 0..4 {
                let (x, y) = (a["camera_to_world"][r][k].as_f64().unwrap(), b["camera_to_world"][r][k].as_f64().unwrap());
                assert!((x - y).abs() < 1e-9, "cam{i:02} pose [{r}][{k}]: {x} vs {y}");
            }
        }
    }

    // One video shorter than the others: the scene has the shortest video's frames, the longer
    // videos' extra frames are not left behind.
    let short = d.path().join("short");
    std::fs::create_dir_all(&short).unwrap();
    for c in &cams {
        let n = c["name"].as_str().unwrap();
        std::fs::copy(videos.join(format!("{n}.mp4")), short.join(format!("{n}.mp4"))).unwrap();
    }
    let first = cams[0]["name"].as_str().unwrap();
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(videos.join(format!("{first}.mp4")))
        .args(["-frames:v", "4", "-c:v", "libx264", "-crf", "8", "-pix_fmt", "yuv444p"])
        .arg(short.join(format!("{first}.mp4")))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out5 = d.path().join("from_short");
    let msg = run_ok(&["import", "--videos", short.to_str().unwrap(), "--cameras", cal.to_str().unwrap(), "--out", out5.to_str().unwrap()]);
    assert!(msg.contains("4 frame") && msg.contains("the first 4 of each are used"), "{msg}");
    let last = cams[1]["name"].as_str().unwrap();
    assert!(out5.join("images").join(last).join("00003.png").exists() && !out5.join("images").join(last).join("00004.png").exists());

    // Without ffmpeg on PATH: one line naming it.
    let o = bin()
        .env("PATH", "")
        .args(["import", "--videos", v, "--cameras", cal.to_str().unwrap(), "--out"])
        .arg(d.path().join("x"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("ffprobe") && e.contains("not found on PATH") && e.trim().lines().count() == 1, "{e}");
    // A video without a calibrated camera, named.
    std::fs::copy(videos.join(format!("{}.mp4", pairs[0].0)), videos.join("stray.mp4")).unwrap();
    let o = bin().args(["import", "--videos", v, "--cameras", cal.to_str().unwrap(), "--out"]).arg(d.path().join("y")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("stray") && e.contains("scene.json"), "{e}");
    // A file that is not a video, named.
    std::fs::remove_file(videos.join("stray.mp4")).unwrap();
    std::fs::write(videos.join(format!("{}.mp4", pairs[0].0)), b"not a video").unwrap();
    let o = bin().args(["import", "--videos", v, "--cameras", cal.to_str().unwrap(), "--out"]).arg(d.path().join("z")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains(&format!("{}.mp4", pairs[0].0)) && e.contains("not a readable video"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(!d.path().join("z").exists(), "a failed import leaves no output");
}
