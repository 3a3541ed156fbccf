//! COLMAP sparse models, text (`cameras.txt`, `images.txt`, `points3D.txt`) and binary
//! (`*.bin`), following COLMAP's documented layouts (no Rust crate reads them). Poses in
//! images.* are world-to-camera (qw qx qy qz, t) in OpenCV axes.

use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;
use uf_geom::lens::{Intrinsics, COLMAP_MODELS as MODELS};
use uf_geom::{DMat3, DMat4, DQuat, DVec3};

/// A COLMAP camera model as read; `params` in COLMAP's order.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub model: String,
    pub width: usize,
    pub height: usize,
    pub params: Vec<f64>,
}

impl ColmapCamera {
    /// Pinhole part and lens model (every COLMAP camera model is supported).
    pub fn intrinsics(&self) -> std::result::Result<Intrinsics, String> {
        Intrinsics::from_colmap(&self.model, &self.params).map_err(|e| format!("camera {}: {e}", self.id))
    }
}

/// A registered image: world-to-camera rotation (qw, qx, qy, qz) and translation.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    pub qvec: [f64; 4],
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
}

impl ColmapImage {
    /// Camera-to-world in OpenCV axes.
    pub fn camera_to_world(&self) -> DMat4 {
        let [w, x, y, z] = self.qvec;
        let r = DMat3::from_quat(DQuat::from_xyzw(x, y, z, w).normalize());
        let rt = r.transpose();
        let c = -(rt * DVec3::from_array(self.tvec));
        DMat4::from_cols(rt.x_axis.extend(0.0), rt.y_axis.extend(0.0), rt.z_axis.extend(0.0), c.extend(1.0))
    }
}

/// A sparse 3D point with its colour, reprojection error and track length.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapPoint {
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub error: f64,
    pub track_len: usize,
}

/// A whole sparse model; `images` is empty when neither images.bin nor images.txt exists.
#[derive(Clone, Debug, Default)]
pub struct ColmapModel {
    pub cameras: BTreeMap<u32, ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<ColmapPoint>,
}

/// Little-endian cursor that reports truncation against the file name.
struct Cur<'a> {
    b: &'a [u8],
    i: usize,
    path: &'a Path,
}

impl<'a> Cur<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.i + n > self.b.len() {
            return Err(Error::new(self.path, format!("truncated file (needed {n} bytes at offset {})", self.i)));
        }
        let s = &self.b[self.i..self.i + n];
        self.i += n;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    /// A count that must fit in the bytes left, each item at least `min_item` bytes.
    fn count(&mut self, min_item: usize) -> Result<usize> {
        let n = self.u64()?;
        let left = (self.b.len() - self.i) as u64;
        if n.saturating_mul(min_item as u64) > left {
            return Err(Error::new(self.path, format!("count {n} exceeds the file size (corrupt or truncated)")));
        }
        Ok(n as usize)
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    crate::limits::read_regular(path)
}

fn finite_or_err(path: &Path, what: &str, v: &[f64]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::new(path, format!("{what} has non-finite values")))
    }
}

pub fn read_cameras_bin(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
    let b = read_bytes(path)?;
    let mut c = Cur { b: &b, i: 0, path };
    let n = c.count(24)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let id = c.u32()?;
        let model_id = c.u32()? as usize;
        let (model, np) =
            *MODELS.get(model_id).ok_or_else(|| Error::new(path, format!("camera {id}: unknown COLMAP model id {model_id}")))?;
        let width = c.u64()? as usize;
        let height = c.u64()? as usize;
        let params = (0..np).map(|_| c.f64()).collect::<Result<Vec<_>>>()?;
        finite_or_err(path, &format!("camera {id}"), &params)?;
        out.insert(id, ColmapCamera { id, model: model.to_string(), width, height, params });
    }
    Ok(out)
}

pub fn read_images_bin(path: &Path) -> Result<Vec<ColmapImage>> {
    let b = read_bytes(path)?;
    let mut c = Cur { b: &b, i: 0, path };
    let n = c.count(64)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let id = c.u32()?;
        let qvec = [c.f64()?, c.f64()?, c.f64()?, c.f64()?];
        let tvec = [c.f64()?, c.f64()?, c.f64()?];
        finite_or_err(path, &format!("image {id} pose"), &[qvec.as_slice(), tvec.as_slice()].concat())?;
        let camera_id = c.u32()?;
        let mut name = Vec::new();
        loop {
            match c.u8()? {
                0 => break,
                ch => name.push(ch),
            }
        }
        let np = c.count(24)?;
        c.take(np * 24)?;
        out.push(ColmapImage { id, qvec, tvec, camera_id, name: String::from_utf8_lossy(&name).into_owned() });
    }
    Ok(out)
}

pub fn read_points_bin(path: &Path) -> Result<Vec<ColmapPoint>> {
    let b = read_bytes(path)?;
    let mut c = Cur { b: &b, i: 0, path };
    let n = c.count(51)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let _id = c.u64()?;
        let xyz = [c.f64()?, c.f64()?, c.f64()?];
        let rgb = [c.u8()?, c.u8()?, c.u8()?];
        let error = c.f64()?;
        let tl = c.count(8)?;
        c.take(tl * 8)?;
        finite_or_err(path, "point", &xyz)?;
        out.push(ColmapPoint { xyz, rgb, error, track_len: tl });
    }
    Ok(out)
}

fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn parse<T: std::str::FromStr>(path: &Path, line: usize, tok: Option<&str>, what: &str) -> Result<T> {
    tok.and_then(|t| t.parse().ok()).ok_or_else(|| Error::new(path, format!("line {line}: bad or missing {what}")))
}

pub fn read_cameras_txt(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
    let text = String::from_utf8_lossy(&read_bytes(path)?).into_owned();
    let mut out = BTreeMap::new();
    for (ln, l) in data_lines(&text) {
        let mut t = l.split_whitespace();
        let id: u32 = parse(path, ln, t.next(), "camera id")?;
        let model = t.next().ok_or_else(|| Error::new(path, format!("line {ln}: missing model")))?.to_string();
        let np = MODELS
            .iter()
            .find(|m| m.0 == model)
            .map(|m| m.1)
            .ok_or_else(|| Error::new(path, format!("line {ln}: unknown COLMAP model {model}")))?;
        let width = parse(path, ln, t.next(), "width")?;
        let height = parse(path, ln, t.next(), "height")?;
        let params = (0..np).map(|_| parse(path, ln, t.next(), "camera parameter")).collect::<Result<Vec<f64>>>()?;
        finite_or_err(path, &format!("camera {id}"), &params)?;
        out.insert(id, ColmapCamera { id, model, width, height, params });
    }
    Ok(out)
}

pub fn read_images_txt(path: &Path) -> Result<Vec<ColmapImage>> {
    let text = String::from_utf8_lossy(&read_bytes(path)?).into_owned();
    let mut out = Vec::new();
    // Two lines per image; the second (2D points) may be empty, so walk raw lines.
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        let ln = i + 1;
        i += 1;
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let mut t = l.split_whitespace();
        let id: u32 = parse(path, ln, t.next(), "image id")?;
        let mut q = [0.0; 4];
        for v in &mut q {
            *v = parse(path, ln, t.next(), "quaternion")?;
        }
        let mut tv = [0.0; 3];
        for v in &mut tv {
            *v = parse(path, ln, t.next(), "translation")?;
        }
        finite_or_err(path, &format!("line {ln}: pose"), &[q.as_slice(), tv.as_slice()].concat())?;
        let camera_id = parse(path, ln, t.next(), "camera id")?;
        let name = t.collect::<Vec<_>>().join(" ");
        if name.is_empty() {
            return Err(Error::new(path, format!("line {ln}: missing image name")));
        }
        out.push(ColmapImage { id, qvec: q, tvec: tv, camera_id, name });
        // Skip the points2D line (X Y POINT3D_ID triples, possibly none) when there is one:
        // files written without it must not lose every second image to the skip.
        let is_points = |l: &str| {
            let toks: Vec<&str> = l.split_whitespace().collect();
            toks.len().is_multiple_of(3) && toks.iter().all(|t| t.parse::<f64>().is_ok())
        };
        if i < lines.len() && is_points(lines[i]) {
            i += 1;
        }
    }
    Ok(out)
}

pub fn read_points_txt(path: &Path) -> Result<Vec<ColmapPoint>> {
    let text = String::from_utf8_lossy(&read_bytes(path)?).into_owned();
    let mut out = Vec::new();
    for (ln, l) in data_lines(&text) {
        let t: Vec<&str> = l.split_whitespace().collect();
        if t.len() < 8 {
            return Err(Error::new(path, format!("line {ln}: expected at least 8 fields")));
        }
        let xyz = [parse(path, ln, Some(t[1]), "x")?, parse(path, ln, Some(t[2]), "y")?, parse(path, ln, Some(t[3]), "z")?];
        finite_or_err(path, &format!("line {ln}: point"), &xyz)?;
        let rgb = [parse(path, ln, Some(t[4]), "r")?, parse(path, ln, Some(t[5]), "g")?, parse(path, ln, Some(t[6]), "b")?];
        out.push(ColmapPoint { xyz, rgb, error: parse(path, ln, Some(t[7]), "error")?, track_len: (t.len() - 8) / 2 });
    }
    Ok(out)
}

/// Reads a sparse model directory, binary preferred over text for each file; images are
/// optional (the caller may supply poses another way).
pub fn read_model(dir: &Path) -> Result<ColmapModel> {
    let pick = |stem: &str| {
        let b = dir.join(format!("{stem}.bin"));
        let t = dir.join(format!("{stem}.txt"));
        if b.is_file() {
            Some((b, true))
        } else if t.is_file() {
            Some((t, false))
        } else {
            None
        }
    };
    let cameras = match pick("cameras") {
        Some((p, true)) => read_cameras_bin(&p)?,
        Some((p, false)) => read_cameras_txt(&p)?,
        None => return Err(Error::new(dir, "no cameras.bin or cameras.txt in the COLMAP model")),
    };
    let images = match pick("images") {
        Some((p, true)) => read_images_bin(&p)?,
        Some((p, false)) => read_images_txt(&p)?,
        None => Vec::new(),
    };
    let points = match pick("points3D") {
        Some((p, true)) => read_points_bin(&p)?,
        Some((p, false)) => read_points_txt(&p)?,
        None => Vec::new(),
    };
    for im in &images {
        if !cameras.contains_key(&im.camera_id) {
            return Err(Error::new(dir, format!("image {} refers to missing camera {}", im.name, im.camera_id)));
        }
    }
    Ok(ColmapModel { cameras, images, points })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// COLMAP's model ids (`CAMERA_MODEL_DEFINITIONS` order), each written to cameras.bin as
    /// COLMAP writes it, read back to the model name, its parameters and a lens.
    #[test]
    fn every_colmap_model_id_reads_from_cameras_bin() {
        let ids: [(i32, &str); 11] = [
            (0, "SIMPLE_PINHOLE"),
            (1, "PINHOLE"),
            (2, "SIMPLE_RADIAL"),
            (3, "RADIAL"),
            (4, "OPENCV"),
            (5, "OPENCV_FISHEYE"),
            (6, "FULL_OPENCV"),
            (7, "FOV"),
            (8, "SIMPLE_RADIAL_FISHEYE"),
            (9, "RADIAL_FISHEYE"),
            (10, "THIN_PRISM_FISHEYE"),
        ];
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("cameras.bin");
        let mut b = Vec::new();
        b.extend_from_slice(&(ids.len() as u64).to_le_bytes());
        for &(id, name) in &ids {
            let n = MODELS.iter().find(|m| m.0 == name).unwrap().1;
            b.extend_from_slice(&(id as u32 + 1).to_le_bytes());
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&640u64.to_le_bytes());
            b.extend_from_slice(&480u64.to_le_bytes());
            let two_focal = n > 3 && !matches!(name, "SIMPLE_RADIAL" | "RADIAL" | "SIMPLE_RADIAL_FISHEYE" | "RADIAL_FISHEYE");
            for k in 0..n {
                // Focal lengths, then the principal point and coefficients (FOV's omega 0.5).
                let v = if k == 0 || (k == 1 && two_focal) {
                    500.0
                } else if name == "FOV" && k == 4 {
                    0.5
                } else {
                    0.01 * k as f64
                };
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        std::fs::write(&p, &b).unwrap();
        let cams = read_cameras_bin(&p).unwrap();
        assert_eq!(cams.len(), ids.len());
        for &(id, name) in &ids {
            let c = &cams[&(id as u32 + 1)];
            assert_eq!(c.model, name, "model id {id}");
            assert_eq!((c.width, c.height), (640, 480));
            let k = c.intrinsics().unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(k.fx, 500.0, "{name}");
        }
        // An id past the table is an error naming the file.
        b[12..16].copy_from_slice(&11i32.to_le_bytes());
        std::fs::write(&p, &b).unwrap();
        let e = read_cameras_bin(&p).unwrap_err().to_string();
        assert!(e.contains("cameras.bin") && e.contains("11"), "{e}");
    }
}
