//! 8-bit RGB PNG images held as f32 in [0, 1], row-major HxWx3.

use crate::atomic;
use crate::error::{Error, Result};
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    /// Row-major, 3 channels interleaved, values in [0, 1].
    pub data: Vec<f32>,
}

impl RgbImage {
    pub fn new(width: usize, height: usize) -> RgbImage {
        RgbImage { width, height, data: vec![0.0; width * height * 3] }
    }

    pub fn get(&self, x: usize, y: usize) -> [f32; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    pub fn set(&mut self, x: usize, y: usize, c: [f32; 3]) {
        let i = (y * self.width + x) * 3;
        self.data[i..i + 3].copy_from_slice(&c);
    }

    fn to_u8(&self) -> Vec<u8> {
        self.data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect()
    }

    /// Reads an 8-bit RGB(A) PNG (alpha is dropped). `size` (width, height) is checked when given.
    pub fn read(path: &Path, size: Option<(usize, usize)>) -> Result<RgbImage> {
        let img = decode(path, size, "image")?;
        let rgb = img.to_rgb8();
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        Ok(RgbImage { width: w, height: h, data: rgb.into_raw().into_iter().map(|v| v as f32 / 255.0).collect() })
    }

    /// Writes an 8-bit RGB PNG atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let buf = image::RgbImage::from_raw(self.width as u32, self.height as u32, self.to_u8()).expect("buffer size");
        write_png(path, buf.into())
    }
}

/// Decodes an image after checking, from its header alone, that it is a regular file within
/// `limits` and of the expected `size` (width, height) when one is given: a huge or wrong-sized
/// image is refused before its pixels are decoded.
fn decode(path: &Path, size: Option<(usize, usize)>, what: &str) -> Result<image::DynamicImage> {
    crate::limits::regular_file(path)?;
    let cannot = |e: &dyn std::fmt::Display| Error::new(path, format!("cannot read image: {e}"));
    use image::ImageDecoder;
    // One open: the decoder has read the header, and decodes the pixels only if it passes.
    let reader = image::ImageReader::open(path).map_err(|e| cannot(&e))?.with_guessed_format().map_err(|e| cannot(&e))?;
    let decoder = reader.into_decoder().map_err(|e| cannot(&e))?;
    let (w, h) = decoder.dimensions();
    let (w, h) = (w as usize, h as usize);
    crate::limits::image_size(path, w, h)?;
    if let Some((ew, eh)) = size {
        if (w, h) != (ew, eh) {
            return Err(Error::new(path, format!("{what} is {w}x{h} but the camera is {ew}x{eh}")));
        }
    }
    image::DynamicImage::from_decoder(decoder).map_err(|e| cannot(&e))
}

/// Reads an 8-bit grey PNG as a boolean mask (value > 127).
pub fn read_mask(path: &Path, size: Option<(usize, usize)>) -> Result<Vec<bool>> {
    let g = decode(path, size, "mask")?.to_luma8();
    Ok(g.into_raw().into_iter().map(|v| v > 127).collect())
}

/// Reads an 8-bit grey PNG as values in [0, 1] (an alpha map).
pub fn read_grey(path: &Path, size: Option<(usize, usize)>) -> Result<Vec<f32>> {
    let g = decode(path, size, "alpha map")?.to_luma8();
    Ok(g.into_raw().into_iter().map(|v| v as f32 / 255.0).collect())
}

/// Writes values in [0, 1] as an 8-bit grey PNG atomically.
pub fn write_grey(path: &Path, width: usize, height: usize, v: &[f32]) -> Result<()> {
    let bytes8: Vec<u8> = v.iter().map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    write_png(path, image::GrayImage::from_raw(width as u32, height as u32, bytes8).expect("buffer size").into())
}

/// Encodes an image as PNG and writes it atomically.
fn write_png(path: &Path, img: image::DynamicImage) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).map_err(|e| Error::new(path, e.to_string()))?;
    atomic::write_bytes(path, &bytes)
}

/// `image` (RGB rows), flattened onto `from` where its alpha is `alpha`, re-composited onto
/// `to`: c + (1 - a) (to - from), since c = a rgb + (1 - a) from (clamped to [0, 1] against
/// the 8-bit rounding of c and a).
pub fn recomposite(image: &[f32], alpha: &[f32], from: [f32; 3], to: [f32; 3], out: &mut Vec<f32>) {
    out.clear();
    out.extend(image.chunks_exact(3).zip(alpha).flat_map(|(c, &a)| {
        let t = 1.0 - a;
        [0, 1, 2].map(|k| (c[k] + t * (to[k] - from[k])).clamp(0.0, 1.0))
    }));
}

/// Writes a boolean mask as an 8-bit grey PNG (255 = true).
pub fn write_mask(path: &Path, width: usize, height: usize, mask: &[bool]) -> Result<()> {
    let buf = image::GrayImage::from_raw(width as u32, height as u32, mask.iter().map(|&m| if m { 255 } else { 0 }).collect())
        .expect("buffer size");
    write_png(path, buf.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recomposite_moves_an_image_onto_another_background() {
        // Colours and coverages flattened onto `from` become the same colours over `to`.
        let (from, to) = ([1.0f32, 1.0, 1.0], [0.2f32, 0.7, 0.05]);
        let px = [([0.9f32, 0.1, 0.4], 1.0f32), ([0.3, 0.6, 0.2], 0.25), ([0.5, 0.5, 0.5], 0.0)];
        let flat: Vec<f32> = px.iter().flat_map(|(c, a)| [0, 1, 2].map(|k| a * c[k] + (1.0 - a) * from[k])).collect();
        let alpha: Vec<f32> = px.iter().map(|p| p.1).collect();
        let mut out = vec![9.0; 2];
        recomposite(&flat, &alpha, from, to, &mut out);
        assert_eq!(out.len(), 9);
        for (i, (c, a)) in px.iter().enumerate() {
            for k in 0..3 {
                let want = a * c[k] + (1.0 - a) * to[k];
                assert!((out[3 * i + k] - want).abs() < 1e-6, "pixel {i} channel {k}: {} against {want}", out[3 * i + k]);
            }
        }
    }

    #[test]
    fn png_round_trip_quantises_to_8_bit() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.png");
        let mut im = RgbImage::new(5, 4);
        im.set(2, 3, [1.0, 0.5, 0.2]);
        im.write(&p).unwrap();
        let r = RgbImage::read(&p, Some((5, 4))).unwrap();
        for (a, b) in r.data.iter().zip(&im.data) {
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6);
        }
        let e = RgbImage::read(&p, Some((4, 4))).unwrap_err().to_string();
        assert!(e.contains("x.png") && e.contains("5x4"), "{e}");
        std::fs::write(&p, &b"\x89PNG\r\n\x1a\n trunc"[..]).unwrap();
        assert!(RgbImage::read(&p, None).unwrap_err().to_string().contains("cannot read image"));
        let m = d.path().join("m.png");
        let mask = vec![true, false, false, true, true, false];
        write_mask(&m, 3, 2, &mask).unwrap();
        assert_eq!(read_mask(&m, Some((3, 2))).unwrap(), mask);
    }
}
