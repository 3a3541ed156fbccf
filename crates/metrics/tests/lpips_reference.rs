//! LPIPS AlexNet reproduces the reference distances of the shared example images
//! (d(ref, p0) = 0.7219, d(ref, p1) = 0.1376, shared/data/lpips).

use std::path::PathBuf;
use uf_metrics::lpips::{Lpips, Net};

#[test]
fn alexnet_reproduces_the_reference_distances() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lpips");
    if !dir.is_dir() {
        assert!(std::env::var("UNIFUSION_SKIP_SHARED").is_ok(), "shared/data/lpips not found (set UNIFUSION_SKIP_SHARED=1 to skip)");
        return;
    }
    let net = Lpips::load(&dir.join("lpips_alexnet_v0.1_hwio.npz"), Net::Alex).unwrap();
    let img = |n: &str| uf_io_free_read(&dir.join(n));
    let (r, p0, p1) = (img("ex_ref.png"), img("ex_p0.png"), img("ex_p1.png"));
    let d0 = net.distance(&r, &p0, 64, 64);
    let d1 = net.distance(&r, &p1, 64, 64);
    eprintln!("LPIPS alex d(ref,p0) = {d0:.4}, d(ref,p1) = {d1:.4}");
    assert!((d0 - 0.7219).abs() < 1e-3, "{d0}");
    assert!((d1 - 0.1376).abs() < 1e-3, "{d1}");
    assert!(net.distance(&r, &r, 64, 64) < 1e-9);
    // A missing file is a one-line error naming it.
    let e = Lpips::load(&dir.join("nope.npz"), Net::Alex).err().unwrap();
    assert!(e.contains("nope.npz") && !e.contains('\n'));
}

fn uf_io_free_read(p: &std::path::Path) -> Vec<f32> {
    let bytes = std::fs::read(p).unwrap();
    let dec = png_decode(&bytes);
    dec.into_iter().map(|v| v as f32 / 255.0).collect()
}

fn png_decode(bytes: &[u8]) -> Vec<u8> {
    image::load_from_memory(bytes).unwrap().to_rgb8().into_raw()
}

#[test]
fn vgg_loads_and_behaves_like_a_distance() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lpips");
    if !dir.is_dir() {
        assert!(std::env::var("UNIFUSION_SKIP_SHARED").is_ok());
        return;
    }
    let net = Lpips::load(&dir.join("lpips_vgg16_v0.1_hwio.npz"), Net::Vgg).unwrap();
    let (r, p0, p1) =
        (uf_io_free_read(&dir.join("ex_ref.png")), uf_io_free_read(&dir.join("ex_p0.png")), uf_io_free_read(&dir.join("ex_p1.png")));
    let (d0, d1) = (net.distance(&r, &p0, 64, 64), net.distance(&r, &p1, 64, 64));
    eprintln!("LPIPS vgg d(ref,p0) = {d0:.4}, d(ref,p1) = {d1:.4}");
    assert!(net.distance(&r, &r, 64, 64) < 1e-9);
    // Same ordering as AlexNet's reference values: p1 is the closer distortion.
    assert!(d0 > d1 && d1 > 0.0);
}
