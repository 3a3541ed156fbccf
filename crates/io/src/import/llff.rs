//! LLFF `poses_bounds.npy`: N x 17 rows, a 3x5 matrix [R | t | (h, w, f)] per image whose
//! rotation columns are the camera's (down, right, back) axes in world space, then near / far.

use crate::arrays;
use crate::error::{Error, Result};
use std::path::Path;
use uf_geom::{DMat4, DVec3};

/// One LLFF pose: OpenCV camera-to-world, the original (h, w, f), and depth bounds.
#[derive(Clone, Debug)]
pub struct LlffPose {
    pub camera_to_world: DMat4,
    pub hwf: [f64; 3],
    pub bounds: [f64; 2],
}

pub fn read_poses_bounds(path: &Path) -> Result<Vec<LlffPose>> {
    let a = arrays::read_f64_2d(path)?;
    if a.ncols() != 17 {
        return Err(Error::new(path, format!("expected N x 17 poses_bounds, found {:?}", a.dim())));
    }
    let mut out = Vec::new();
    for (i, r) in a.rows().into_iter().enumerate() {
        if r.iter().any(|v| !v.is_finite()) {
            return Err(Error::new(path, format!("row {i} has non-finite values")));
        }
        // Row-major 3x5: m[row][col] = r[row * 5 + col].
        let col = |c: usize| DVec3::new(r[c], r[5 + c], r[10 + c]);
        let (down, right, back, t) = (col(0), col(1), col(2), col(3));
        let c2w = DMat4::from_cols(right.extend(0.0), down.extend(0.0), (-back).extend(0.0), t.extend(1.0));
        out.push(LlffPose { camera_to_world: c2w, hwf: [r[4], r[9], r[14]], bounds: [r[15], r[16]] });
    }
    Ok(out)
}
