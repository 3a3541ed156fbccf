// Real spherical harmonics up to degree 3 in the 3DGS convention (`sh.rs`): the basis, and its
// gradient with respect to the (unit) direction.

const SH_C0: f32 = 0.28209479177387814;
const SH_C1: f32 = 0.4886025119029199;

fn sh_basis(d: vec3<f32>, degree: u32) -> array<f32, 16> {
    var b = array<f32, 16>();
    let x = d.x;
    let y = d.y;
    let z = d.z;
    b[0] = SH_C0;
    if degree >= 1u {
        b[1] = -SH_C1 * y;
        b[2] = SH_C1 * z;
        b[3] = -SH_C1 * x;
    }
    if degree >= 2u {
        let xx = x * x;
        let yy = y * y;
        let zz = z * z;
        b[4] = 1.0925484305920792 * x * y;
        b[5] = -1.0925484305920792 * y * z;
        b[6] = 0.31539156525252005 * (2.0 * zz - xx - yy);
        b[7] = -1.0925484305920792 * x * z;
        b[8] = 0.5462742152960396 * (xx - yy);
        if degree >= 3u {
            b[9] = -0.5900435899266435 * y * (3.0 * xx - yy);
            b[10] = 2.890611442640554 * x * y * z;
            b[11] = -0.4570457994644658 * y * (4.0 * zz - xx - yy);
            b[12] = 0.3731763325901154 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            b[13] = -0.4570457994644658 * x * (4.0 * zz - xx - yy);
            b[14] = 1.445305721320277 * z * (xx - yy);
            b[15] = -0.5900435899266435 * x * (xx - 3.0 * yy);
        }
    }
    return b;
}

// d b_k / d(x, y, z) for k < (degree + 1)^2 (`sh::basis`).
fn sh_grad(d: vec3<f32>, degree: u32) -> array<vec3<f32>, 16> {
    var g = array<vec3<f32>, 16>();
    let x = d.x;
    let y = d.y;
    let z = d.z;
    if degree >= 1u {
        g[1] = vec3<f32>(0.0, -SH_C1, 0.0);
        g[2] = vec3<f32>(0.0, 0.0, SH_C1);
        g[3] = vec3<f32>(-SH_C1, 0.0, 0.0);
    }
    if degree >= 2u {
        let xx = x * x;
        let yy = y * y;
        let zz = z * z;
        let c20 = 1.0925484305920792;
        let c21 = -1.0925484305920792;
        let c22 = 0.31539156525252005;
        let c23 = -1.0925484305920792;
        let c24 = 0.5462742152960396;
        g[4] = vec3<f32>(c20 * y, c20 * x, 0.0);
        g[5] = vec3<f32>(0.0, c21 * z, c21 * y);
        g[6] = vec3<f32>(-2.0 * c22 * x, -2.0 * c22 * y, 4.0 * c22 * z);
        g[7] = vec3<f32>(c23 * z, 0.0, c23 * x);
        g[8] = vec3<f32>(2.0 * c24 * x, -2.0 * c24 * y, 0.0);
        if degree >= 3u {
            let c30 = -0.5900435899266435;
            let c31 = 2.890611442640554;
            let c32 = -0.4570457994644658;
            let c33 = 0.3731763325901154;
            let c34 = -0.4570457994644658;
            let c35 = 1.445305721320277;
            let c36 = -0.5900435899266435;
            g[9] = vec3<f32>(c30 * 6.0 * x * y, c30 * (3.0 * xx - 3.0 * yy), 0.0);
            g[10] = vec3<f32>(c31 * y * z, c31 * x * z, c31 * x * y);
            g[11] = vec3<f32>(-2.0 * c32 * x * y, c32 * (4.0 * zz - xx - 3.0 * yy), 8.0 * c32 * y * z);
            g[12] = vec3<f32>(-6.0 * c33 * x * z, -6.0 * c33 * y * z, c33 * (6.0 * zz - 3.0 * xx - 3.0 * yy));
            g[13] = vec3<f32>(c34 * (4.0 * zz - 3.0 * xx - yy), -2.0 * c34 * x * y, 8.0 * c34 * x * z);
            g[14] = vec3<f32>(2.0 * c35 * x * z, -2.0 * c35 * y * z, c35 * (xx - yy));
            g[15] = vec3<f32>(c36 * (3.0 * xx - 3.0 * yy), -6.0 * c36 * x * y, 0.0);
        }
    }
    return g;
}
