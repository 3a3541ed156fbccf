// L_order (losses::order) or L_consist (losses::consistency) of one ordered view pair (k, j)
// at one time: each pixel of k unprojected with k's depth and projected into j, the relative
// gap h = (D_j(u') - z) / D_j(u') with D_j sampled bilinearly (uf_geom::Bilinear).
// Mode 0, L_order: the hinge max(0, h), counting at max_violation without gradient above it;
// its gradient into k's pixel and, times surface_share, into j's four taps.
// Mode 1, L_consist: Tukey's biweight of h with band tau (consistency::tukey); its gradient
// into k's pixel and j's four taps.
// The value into sums[slot]. q = [n_k, w_j, h_j, slot, then as f32: the rows of R_j^T (9),
// a = R_j^T (c_k - c_j) (3), fx, fy, cx, cy of j, W = weight x norm, surface_share,
// max_violation or tau, then the mode as u32].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> rays_k: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dep_k: array<f32>;
@group(0) @binding(4) var<storage, read> dep_j: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let ww = f(q[20]);
    var x = 0.0;
    if i < q[0] {
        let wj = q[1];
        let hj = q[2];
        let rw = rays_k[i].xyz;
        let b = vec3<f32>(
            dot(vec3<f32>(f(q[4]), f(q[5]), f(q[6])), rw),
            dot(vec3<f32>(f(q[7]), f(q[8]), f(q[9])), rw),
            dot(vec3<f32>(f(q[10]), f(q[11]), f(q[12])), rw),
        );
        let z = dep_k[i];
        let p = vec3<f32>(f(q[13]), f(q[14]), f(q[15])) + b * z;
        if z > 0.0 && p.z > 1e-6 {
            let fxj = f(q[16]);
            let fyj = f(q[17]);
            let bx = fxj * p.x / p.z + f(q[18]) - 0.5;
            let by = fyj * p.y / p.z + f(q[19]) - 0.5;
            if bx >= 0.0 && by >= 0.0 && bx <= f32(wj - 1u) && by <= f32(hj - 1u) {
                let x0 = min(u32(floor(bx)), wj - 2u);
                let y0 = min(u32(floor(by)), hj - 2u);
                let x1 = min(x0 + 1u, wj - 1u);
                let y1 = min(y0 + 1u, hj - 1u);
                let tx = bx - f32(x0);
                let ty = by - f32(y0);
                let i00 = y0 * wj + x0;
                let i10 = y0 * wj + x1;
                let i01 = y1 * wj + x0;
                let i11 = y1 * wj + x1;
                let w00 = (1.0 - tx) * (1.0 - ty);
                let w10 = tx * (1.0 - ty);
                let w01 = (1.0 - tx) * ty;
                let w11 = tx * ty;
                let v00 = dep_j[i00];
                let v10 = dep_j[i10];
                let v01 = dep_j[i01];
                let v11 = dep_j[i11];
                let dhat = w00 * v00 + w10 * v10 + w01 * v01 + w11 * v11;
                if dhat > 1e-9 {
                    let hv = (dhat - p.z) / dhat;
                    let cap = f(q[22]);
                    // The loss's derivative in h (0: no gradient) and the surface side's share.
                    var psi = 0.0;
                    var share = f(q[21]);
                    if q[23] == 0u {
                        if hv > cap {
                            x = cap;
                        } else if hv > 0.0 {
                            x = hv;
                            psi = 1.0;
                        }
                    } else {
                        let full = cap * cap / 6.0;
                        let s = hv / cap;
                        share = 1.0;
                        if abs(s) >= 1.0 {
                            x = full;
                        } else {
                            let m = 1.0 - s * s;
                            x = full * (1.0 - m * m * m);
                            psi = hv * m * m;
                        }
                    }
                    if psi != 0.0 {
                        let dh_dz = -1.0 / dhat;
                        let dh_dd = p.z / (dhat * dhat);
                        let gu = (v10 - v00) * (1.0 - ty) + (v11 - v01) * ty;
                        let gv = (v01 - v00) * (1.0 - tx) + (v11 - v10) * tx;
                        let du = fxj * (b.x * p.z - p.x * b.z) / (p.z * p.z);
                        let dv = fyj * (b.y * p.z - p.y * b.z) / (p.z * p.z);
                        gk_add(i, ww * psi * (dh_dz * b.z + dh_dd * (gu * du + gv * dv)));
                        if share != 0.0 {
                            let s = ww * psi * share * dh_dd;
                            gj_add(i00, s * w00);
                            gj_add(i10, s * w10);
                            gj_add(i01, s * w01);
                            gj_add(i11, s * w11);
                        }
                    }
                }
            }
        }
    }
    grad_sum(lid, ww * x, q[3]);
}
