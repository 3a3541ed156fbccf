//! npy arrays (float32) with shape and finiteness checks that name the file.

use crate::atomic;
use crate::error::{Error, Result};
use ndarray::{Array2, Array3};
use ndarray_npy::{ReadNpyExt, ViewNpyExt, WriteNpyExt};
use std::path::Path;

/// The file's bytes, after checking that its header's shape fits them: the array is then
/// read from memory, so a header that claims a huge shape is refused without allocating it
/// (ndarray-npy's `view_npy` checks the data length against the buffer).
fn npy_bytes<T: ndarray_npy::ViewElement>(path: &Path) -> Result<Vec<u8>> {
    let bytes = crate::limits::read_regular(path)?;
    // Only the length verdicts are taken from the view; every other complaint (dtype, ndim,
    // alignment, byte order) is left to `read_npy`, which reports it before allocating.
    match ndarray::ArrayViewD::<T>::view_npy(&bytes) {
        Err(ndarray_npy::ViewNpyError::MissingBytes(n)) => {
            Err(Error::new(path, format!("the header declares {n} more bytes of data than the file holds")))
        }
        Err(ndarray_npy::ViewNpyError::LengthOverflow) => Err(Error::new(path, "the header declares a shape too large to address")),
        _ => Ok(bytes),
    }
}

fn npy_err(path: &Path, e: ndarray_npy::ReadNpyError) -> Error {
    use ndarray_npy::ReadNpyError as E;
    let msg = match &e {
        E::WrongDescriptor(d) => format!("expected a float32 array, found dtype {d:?}"),
        E::WrongNdim(want, got) => format!("expected a {}-D array, found {got}-D", want.unwrap_or(0)),
        _ => format!("not a readable npy file ({e})"),
    };
    Error::new(path, msg)
}

/// Reads a float32 2-D array. `shape` (rows, cols) is checked when given.
pub fn read_f32_2d(path: &Path, shape: Option<(usize, usize)>) -> Result<Array2<f32>> {
    let a = Array2::<f32>::read_npy(&npy_bytes::<f32>(path)?[..]).map_err(|e| npy_err(path, e))?;
    if let Some((h, w)) = shape {
        if a.dim() != (h, w) {
            return Err(Error::new(path, format!("shape {:?} does not match the camera's {h}x{w}", a.dim())));
        }
    }
    Ok(a.as_standard_layout().into_owned())
}

/// Reads a float32 3-D array. `shape` is checked when given.
pub fn read_f32_3d(path: &Path, shape: Option<(usize, usize, usize)>) -> Result<Array3<f32>> {
    let a = Array3::<f32>::read_npy(&npy_bytes::<f32>(path)?[..]).map_err(|e| npy_err(path, e))?;
    if let Some(s) = shape {
        if a.dim() != s {
            return Err(Error::new(path, format!("shape {:?} does not match the expected {s:?}", a.dim())));
        }
    }
    Ok(a.as_standard_layout().into_owned())
}

/// Reads a float64 2-D array of any shape (LLFF poses_bounds.npy).
pub fn read_f64_2d(path: &Path) -> Result<Array2<f64>> {
    Array2::<f64>::read_npy(&npy_bytes::<f64>(path)?[..]).map_err(|e| npy_err(path, e))
}

/// Fails with the file name when any value is NaN or infinite.
pub fn check_finite(path: &Path, data: &[f32]) -> Result<()> {
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(Error::new(path, format!("non-finite value {} at flat index {i}", data[i])));
    }
    Ok(())
}

/// Writes a float32 2-D array atomically.
pub fn write_f32_2d(path: &Path, a: &Array2<f32>) -> Result<()> {
    atomic::write_with(path, |w| a.write_npy(w).map_err(std::io::Error::other))
}

/// Writes a float32 3-D array atomically.
pub fn write_f32_3d(path: &Path, a: &Array3<f32>) -> Result<()> {
    atomic::write_with(path, |w| a.write_npy(w).map_err(std::io::Error::other))
}

/// Builds an (h, w) array from a row-major vector.
pub fn from_vec(h: usize, w: usize, v: Vec<f32>) -> Array2<f32> {
    Array2::from_shape_vec((h, w), v).expect("vector length is h*w")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip_and_errors() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.npy");
        let a = from_vec(2, 3, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        write_f32_2d(&p, &a).unwrap();
        assert_eq!(read_f32_2d(&p, Some((2, 3))).unwrap(), a);
        let e = read_f32_2d(&p, Some((3, 2))).unwrap_err().to_string();
        assert!(e.contains("a.npy") && e.contains("shape"), "{e}");
        let e = read_f32_3d(&p, None).unwrap_err().to_string();
        assert!(e.contains("3-D"), "{e}");
        let q = d.path().join("b.npy");
        ndarray::Array2::<f64>::zeros((2, 2)).write_npy(std::fs::File::create(&q).unwrap()).unwrap();
        let e = read_f32_2d(&q, None).unwrap_err().to_string();
        assert!(e.contains("float32"), "{e}");
        std::fs::write(&q, b"\x93NUMPY garbage").unwrap();
        assert!(read_f32_2d(&q, None).unwrap_err().to_string().contains("b.npy"));
        let e = read_f32_2d(&d.path().join("missing.npy"), None).unwrap_err().to_string();
        assert!(e.contains("missing.npy") && e.contains("cannot read"));
        assert!(check_finite(&p, &[1.0, f32::NAN]).unwrap_err().to_string().contains("non-finite"));
    }
}
