//! Real spherical harmonics up to degree 3 in the 3DGS convention (same constants and signs),
//! with the gradient of every basis function with respect to the (unit) direction.

pub const C0: f64 = 0.28209479177387814;
const C1: f64 = 0.4886025119029199;
const C2: [f64; 5] = [1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396];
const C3: [f64; 7] = [
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
];

/// Number of coefficients per channel for a degree.
pub fn coeffs(degree: usize) -> usize {
    (degree + 1) * (degree + 1)
}

/// Basis values b[k] for k < coeffs(degree) (the forward pass needs no gradients).
pub fn values(d: [f64; 3], degree: usize) -> [f64; 16] {
    let [x, y, z] = d;
    let mut b = [0.0; 16];
    b[0] = C0;
    if degree >= 1 {
        b[1] = -C1 * y;
        b[2] = C1 * z;
        b[3] = -C1 * x;
    }
    if degree >= 2 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        b[4] = C2[0] * x * y;
        b[5] = C2[1] * y * z;
        b[6] = C2[2] * (2.0 * zz - xx - yy);
        b[7] = C2[3] * x * z;
        b[8] = C2[4] * (xx - yy);
        if degree >= 3 {
            b[9] = C3[0] * y * (3.0 * xx - yy);
            b[10] = C3[1] * x * y * z;
            b[11] = C3[2] * y * (4.0 * zz - xx - yy);
            b[12] = C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            b[13] = C3[4] * x * (4.0 * zz - xx - yy);
            b[14] = C3[5] * z * (xx - yy);
            b[15] = C3[6] * x * (xx - 3.0 * yy);
        }
    }
    b
}

/// Basis values b[k] and their gradients db[k] = d b_k / d(x, y, z) for k < coeffs(degree).
pub fn basis(d: [f64; 3], degree: usize) -> ([f64; 16], [[f64; 3]; 16]) {
    let [x, y, z] = d;
    let mut b = [0.0; 16];
    let mut g = [[0.0; 3]; 16];
    b[0] = C0;
    if degree >= 1 {
        b[1] = -C1 * y;
        g[1] = [0.0, -C1, 0.0];
        b[2] = C1 * z;
        g[2] = [0.0, 0.0, C1];
        b[3] = -C1 * x;
        g[3] = [-C1, 0.0, 0.0];
    }
    if degree >= 2 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        b[4] = C2[0] * x * y;
        g[4] = [C2[0] * y, C2[0] * x, 0.0];
        b[5] = C2[1] * y * z;
        g[5] = [0.0, C2[1] * z, C2[1] * y];
        b[6] = C2[2] * (2.0 * zz - xx - yy);
        g[6] = [-2.0 * C2[2] * x, -2.0 * C2[2] * y, 4.0 * C2[2] * z];
        b[7] = C2[3] * x * z;
        g[7] = [C2[3] * z, 0.0, C2[3] * x];
        b[8] = C2[4] * (xx - yy);
        g[8] = [2.0 * C2[4] * x, -2.0 * C2[4] * y, 0.0];
        if degree >= 3 {
            b[9] = C3[0] * y * (3.0 * xx - yy);
            g[9] = [C3[0] * 6.0 * x * y, C3[0] * (3.0 * xx - 3.0 * yy), 0.0];
            b[10] = C3[1] * x * y * z;
            g[10] = [C3[1] * y * z, C3[1] * x * z, C3[1] * x * y];
            b[11] = C3[2] * y * (4.0 * zz - xx - yy);
            g[11] = [-2.0 * C3[2] * x * y, C3[2] * (4.0 * zz - xx - 3.0 * yy), 8.0 * C3[2] * y * z];
            b[12] = C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            g[12] = [-6.0 * C3[3] * x * z, -6.0 * C3[3] * y * z, C3[3] * (6.0 * zz - 3.0 * xx - 3.0 * yy)];
            b[13] = C3[4] * x * (4.0 * zz - xx - yy);
            g[13] = [C3[4] * (4.0 * zz - 3.0 * xx - yy), -2.0 * C3[4] * x * y, 8.0 * C3[4] * x * z];
            b[14] = C3[5] * z * (xx - yy);
            g[14] = [2.0 * C3[5] * x * z, -2.0 * C3[5] * y * z, C3[5] * (xx - yy)];
            b[15] = C3[6] * x * (xx - 3.0 * yy);
            g[15] = [C3[6] * (3.0 * xx - 3.0 * yy), -6.0 * C3[6] * x * y, 0.0];
        }
    }
    (b, g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_the_basis_without_gradients() {
        for d in [[0.3, -0.5, 0.81], [1.0, 0.0, 0.0], [-0.2, 0.9, -0.38]] {
            for degree in 0..=3 {
                assert_eq!(values(d, degree), basis(d, degree).0);
            }
        }
    }

    #[test]
    fn basis_gradients_match_finite_differences() {
        let d = [0.3, -0.5, 0.81];
        let (_, g) = basis(d, 3);
        let h = 1e-6;
        for k in 0..16 {
            for a in 0..3 {
                let mut p = d;
                p[a] += h;
                let mut m = d;
                m[a] -= h;
                let fd = (basis(p, 3).0[k] - basis(m, 3).0[k]) / (2.0 * h);
                assert!((fd - g[k][a]).abs() < 1e-7, "b{k} d{a}: {fd} vs {}", g[k][a]);
            }
        }
    }
}
