//! PLY files through the `ply-rs-bw` crate: a generic "vertex" table of named scalar columns
//! (binary little-endian float32, plus optional uchar red/green/blue), used for coloured point
//! clouds and for the 3DGS/2DGS Gaussian layout (docs/INTERFACES.md).

use crate::atomic;
use crate::error::{Error, Result};
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{Addable, DefaultElement, ElementDef, Encoding, Ply, Property, PropertyDef, PropertyType, ScalarType};
use ply_rs_bw::writer::Writer;
use std::collections::BTreeMap;
use std::path::Path;

/// Named float columns of equal length, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VertexTable {
    pub columns: Vec<(String, Vec<f32>)>,
    /// Optional per-vertex colour written as uchar red, green, blue.
    pub rgb: Option<Vec<[u8; 3]>>,
}

impl VertexTable {
    pub fn len(&self) -> usize {
        self.columns.first().map(|c| c.1.len()).or(self.rgb.as_ref().map(|c| c.len())).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn column(&self, name: &str) -> Option<&[f32]> {
        self.columns.iter().find(|c| c.0 == name).map(|c| c.1.as_slice())
    }
}

/// Writes a vertex table as binary little-endian PLY, atomically.
pub fn write_vertices(path: &Path, t: &VertexTable) -> Result<()> {
    let n = t.len();
    for (name, c) in &t.columns {
        if c.len() != n {
            return Err(Error::new(path, format!("column {name} has {} values, expected {n}", c.len())));
        }
    }
    let mut ply = Ply::<DefaultElement>::new();
    ply.header.encoding = Encoding::BinaryLittleEndian;
    let mut el = ElementDef::new("vertex".to_string());
    for (name, _) in &t.columns {
        el.properties.add(PropertyDef::new(name.clone(), PropertyType::Scalar(ScalarType::Float)));
    }
    if t.rgb.is_some() {
        for name in ["red", "green", "blue"] {
            el.properties.add(PropertyDef::new(name.to_string(), PropertyType::Scalar(ScalarType::UChar)));
        }
    }
    el.count = n;
    ply.header.elements.add(el);
    let mut rows = Vec::with_capacity(n);
    for i in 0..n {
        let mut e = DefaultElement::new();
        for (name, c) in &t.columns {
            e.insert(name.clone(), Property::Float(c[i]));
        }
        if let Some(rgb) = &t.rgb {
            for (k, name) in ["red", "green", "blue"].iter().enumerate() {
                e.insert(name.to_string(), Property::UChar(rgb[i][k]));
            }
        }
        rows.push(e);
    }
    ply.payload.insert("vertex".to_string(), rows);
    let writer = Writer::new();
    atomic::write_with(path, |w| writer.write_ply(w, &mut ply).map(|_| ()))
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v as f64,
        Property::UChar(v) => v as f64,
        Property::Short(v) => v as f64,
        Property::UShort(v) => v as f64,
        Property::Int(v) => v as f64,
        Property::UInt(v) => v as f64,
        Property::Float(v) => v as f64,
        Property::Double(v) => v,
        _ => return None,
    })
}

/// Reads the "vertex" element of any PLY (ASCII or binary) as float columns. uchar
/// red/green/blue become `rgb`; other scalar properties become columns.
pub fn read_vertices(path: &Path) -> Result<VertexTable> {
    crate::limits::regular_file(path)?;
    let f = std::fs::File::open(path).map_err(|e| Error::new(path, format!("cannot open: {e}")))?;
    let mut r = std::io::BufReader::new(f);
    let ply = Parser::<DefaultElement>::new().read_ply(&mut r).map_err(|e| Error::new(path, format!("not a readable PLY file ({e})")))?;
    let el = ply.header.elements.get("vertex").ok_or_else(|| Error::new(path, "PLY has no vertex element"))?;
    let rows = ply.payload.get("vertex").map(|v| v.as_slice()).unwrap_or(&[]);
    if rows.is_empty() {
        return Err(Error::new(path, "PLY has no vertices"));
    }
    let names: Vec<String> = el.properties.keys().cloned().collect();
    let mut cols: BTreeMap<&str, Vec<f32>> = BTreeMap::new();
    for row in rows {
        for name in &names {
            let v = row.get(name).and_then(scalar).ok_or_else(|| Error::new(path, format!("property {name} is not a scalar")))?;
            cols.entry(name.as_str()).or_default().push(v as f32);
        }
    }
    let has_rgb = ["red", "green", "blue"].iter().all(|c| cols.contains_key(c));
    let rgb = has_rgb.then(|| (0..rows.len()).map(|i| [cols["red"][i] as u8, cols["green"][i] as u8, cols["blue"][i] as u8]).collect());
    let columns = names
        .iter()
        .filter(|n| !(has_rgb && matches!(n.as_str(), "red" | "green" | "blue")))
        .map(|n| (n.clone(), cols.remove(n.as_str()).unwrap_or_default()))
        .collect();
    Ok(VertexTable { columns, rgb })
}

/// A coloured point cloud.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
}

impl PointCloud {
    pub fn write(&self, path: &Path) -> Result<()> {
        let col = |k: usize| self.positions.iter().map(|p| p[k]).collect::<Vec<f32>>();
        let t = VertexTable {
            columns: vec![("x".into(), col(0)), ("y".into(), col(1)), ("z".into(), col(2))],
            rgb: (self.colors.len() == self.positions.len()).then(|| self.colors.clone()),
        };
        write_vertices(path, &t)
    }

    /// Reads x, y, z (and colour if present); rejects non-finite positions.
    pub fn read(path: &Path) -> Result<PointCloud> {
        let t = read_vertices(path)?;
        let get = |n: &str| t.column(n).ok_or_else(|| Error::new(path, format!("PLY vertex has no '{n}' property")));
        let (x, y, z) = (get("x")?, get("y")?, get("z")?);
        let positions: Vec<[f32; 3]> = (0..x.len()).map(|i| [x[i], y[i], z[i]]).collect();
        if positions.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::new(path, "PLY has non-finite positions"));
        }
        Ok(PointCloud { positions, colors: t.rgb.unwrap_or_default() })
    }
}

/// Writes a triangle mesh: float x y z, uchar red green blue per vertex, and a "face" element
/// of uchar-counted int vertex_indices (what MeshLab, Open3D and Blender read).
pub fn write_mesh(path: &Path, positions: &[[f32; 3]], colors: &[[u8; 3]], faces: &[[u32; 3]]) -> Result<()> {
    if colors.len() != positions.len() {
        return Err(Error::new(path, format!("{} colours for {} vertices", colors.len(), positions.len())));
    }
    if let Some(f) = faces.iter().find(|f| f.iter().any(|&v| v as usize >= positions.len())) {
        return Err(Error::new(path, format!("face {f:?} refers past the {} vertices", positions.len())));
    }
    let mut ply = Ply::<DefaultElement>::new();
    ply.header.encoding = Encoding::BinaryLittleEndian;
    let mut el = ElementDef::new("vertex".to_string());
    for name in ["x", "y", "z"] {
        el.properties.add(PropertyDef::new(name.to_string(), PropertyType::Scalar(ScalarType::Float)));
    }
    for name in ["red", "green", "blue"] {
        el.properties.add(PropertyDef::new(name.to_string(), PropertyType::Scalar(ScalarType::UChar)));
    }
    el.count = positions.len();
    ply.header.elements.add(el);
    let mut fe = ElementDef::new("face".to_string());
    fe.properties.add(PropertyDef::new("vertex_indices".to_string(), PropertyType::List(ScalarType::UChar, ScalarType::Int)));
    fe.count = faces.len();
    ply.header.elements.add(fe);
    let verts = positions
        .iter()
        .zip(colors)
        .map(|(p, c)| {
            let mut e = DefaultElement::new();
            for (k, name) in ["x", "y", "z"].iter().enumerate() {
                e.insert(name.to_string(), Property::Float(p[k]));
            }
            for (k, name) in ["red", "green", "blue"].iter().enumerate() {
                e.insert(name.to_string(), Property::UChar(c[k]));
            }
            e
        })
        .collect();
    let fs = faces
        .iter()
        .map(|f| {
            let mut e = DefaultElement::new();
            e.insert("vertex_indices".to_string(), Property::ListInt(f.iter().map(|&v| v as i32).collect()));
            e
        })
        .collect();
    ply.payload.insert("vertex".to_string(), verts);
    ply.payload.insert("face".to_string(), fs);
    let writer = Writer::new();
    atomic::write_with(path, |w| writer.write_ply(w, &mut ply).map(|_| ()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_cloud_round_trip_and_bad_files() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("p.ply");
        let pc = PointCloud { positions: vec![[0.0, 1.0, 2.0], [-1.5, 2.5, 1e3]], colors: vec![[1, 2, 3], [250, 0, 7]] };
        pc.write(&p).unwrap();
        assert_eq!(PointCloud::read(&p).unwrap(), pc);
        std::fs::write(&p, "").unwrap();
        assert!(PointCloud::read(&p).unwrap_err().to_string().contains("p.ply"));
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nend_header\n").unwrap();
        assert!(PointCloud::read(&p).unwrap_err().to_string().contains("no vertices"));
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n").unwrap();
        assert!(PointCloud::read(&p).unwrap_err().to_string().contains("'y'"));
        std::fs::write(
            &p,
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 nan 2\n",
        )
        .unwrap();
        assert!(PointCloud::read(&p).is_err());
    }
}
