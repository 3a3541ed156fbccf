//! The Depth Anything V2 port against the reference PyTorch implementation: fixtures written by
//! tools/dav2_fixture.py (transformers 4.44.2's port of the official code, re-keyed to the
//! official checkpoint names) for a tiny random-weight model of the same architecture.
#![cfg(feature = "dav2")]

use ndarray::{Array2, Array4};
use ndarray_npy::read_npy;
use std::path::{Path, PathBuf};
use uf_io::RgbImage;
use uf_prior::dav2::{network_size, preprocess, Dav2Config, DepthAnything};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dav2_tiny")
}

fn model() -> DepthAnything {
    DepthAnything::load(&dir().join("model.safetensors"), None).unwrap()
}

/// max |a - b| / max |b|: outputs pass through ReLU, so isolated zeros make per-element relative
/// error meaningless; the scale of the map is the reference.
fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs() as f64));
    a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((*x as f64 - *y as f64).abs())) / scale
}

#[test]
fn architecture_is_read_from_the_weights() {
    let m = model();
    assert_eq!(
        m.config(),
        &Dav2Config { embed_dim: 32, depth: 4, num_heads: 2, features: 16, out_channels: [8, 16, 24, 32], layers: [0, 1, 2, 3], patch: 14 }
    );
}

#[test]
fn network_matches_reference_on_native_and_interpolated_grids() {
    let m = model();
    for name in ["square", "wide"] {
        let x: Array4<f32> = read_npy(dir().join(format!("{name}_input.npy"))).unwrap();
        let want: Array2<f32> = read_npy(dir().join(format!("{name}_expected.npy"))).unwrap();
        let (h, w) = (x.shape()[2], x.shape()[3]);
        let got = m.forward_chw(x.as_slice().unwrap(), h, w).unwrap();
        let e = rel_err(&got, want.as_slice().unwrap());
        eprintln!("{name}: relative error {e:.2e}");
        assert!(e < 1e-4, "{name}: relative error {e:.2e}");
    }
}

#[test]
fn preprocessing_matches_opencv_and_the_official_size_rule() {
    let img = RgbImage::read(&dir().join("image.png"), None).unwrap();
    let want: Array4<f32> = read_npy(dir().join("image_preprocessed.npy")).unwrap();
    let (x, h, w) = preprocess(&img, 28, 14);
    assert_eq!((1, 3, h, w), (want.shape()[0], want.shape()[1], want.shape()[2], want.shape()[3]));
    let e = x.iter().zip(want.iter()).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    eprintln!("preprocess: max abs error {e:.2e}");
    assert!(e < 1e-4, "max abs error {e:.2e} (normalised units)");
    // The official rule on released sizes: 518 lower bound, multiples of 14, round half to even.
    assert_eq!(network_size(640, 480, 518, 14), (686, 518));
    assert_eq!(network_size(480, 640, 518, 14), (518, 686));
    assert_eq!(network_size(1920, 1080, 518, 14), (924, 518));
    assert_eq!(network_size(518, 518, 518, 14), (518, 518));
}

#[test]
fn whole_infer_image_path_matches_reference() {
    let m = model();
    let img = RgbImage::read(&dir().join("image.png"), None).unwrap();
    let want: Array2<f32> = read_npy(dir().join("image_expected.npy")).unwrap();
    let got = m.infer(&img, 28).unwrap();
    assert_eq!(got.dim(), want.dim());
    let e = rel_err(got.as_slice().unwrap(), want.as_slice().unwrap());
    eprintln!("infer_image: relative error {e:.2e}");
    assert!(e < 1e-4, "relative error {e:.2e}");
}

#[test]
fn bad_weights_are_one_line_errors_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("w.safetensors");
    std::fs::write(&p, b"not a safetensors file").unwrap();
    let e = DepthAnything::load(&p, None).err().unwrap().to_string();
    assert!(e.starts_with(&p.display().to_string()) && !e.contains('\n'), "{e}");
    let e = DepthAnything::load(&d.path().join("missing.safetensors"), None).err().unwrap().to_string();
    assert!(e.contains("missing.safetensors") && e.contains("cannot read"), "{e}");
    let e = DepthAnything::load(&dir().join("model.safetensors"), Some(uf_prior::dav2::Encoder::Vits)).err().unwrap().to_string();
    assert!(e.contains("--encoder"), "{e}");
}
