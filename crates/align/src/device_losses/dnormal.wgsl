// L_struct, step 3: dL/dn per pixel: the normal term 1 - n . n0, a mean over the pixels with
// both normals (scr[0]), and the curvature term |k - k0|, a mean over the pixels with both
// curvatures (scr[1]), whose share into a neighbour's normal is gathered here from the
// neighbours rather than scattered; the value of both terms times the loss weight into
// sums[slot]. q = [w, h, slot, w_normal, w_curvature, weight].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> nrm: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> kv: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read> scr: array<u32>;
@group(0) @binding(5) var<storage, read_write> dn: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let w = q[0];
    let h = q[1];
    var x = 0.0;
    if i < w * h {
        let wn = f(q[3]);
        let wc = f(q[4]);
        let cn = f32(scr[0]);
        let cc = f32(scr[1]);
        let n = nrm[2u * i];
        let n0 = nrm[2u * i + 1u];
        var g = vec3<f32>(0.0);
        if wn > 0.0 && cn > 0.0 && n.w > 0.0 && n0.w > 0.0 {
            let k = wn / cn;
            x += k * (1.0 - dot(n.xyz, n0.xyz));
            g -= n0.xyz * k;
        }
        if wc > 0.0 && cc > 0.0 {
            let k = wc / cc;
            let px = i % w;
            let py = i / w;
            // This pixel's own curvature: dk/dn_i = -(1/4) sum n_nb.
            let ki = kv[i];
            if ki.x > -0.5 {
                x += k * abs(ki.x - ki.y);
                let s = k * sgn(ki.x - ki.y);
                var nb = array<u32, 4>(i - 1u, i + 1u, i - w, i + w);
                for (var j = 0u; j < 4u; j++) {
                    g -= nrm[2u * nb[j]].xyz * (0.25 * s);
                }
            }
            // The neighbours' curvatures: dk_c/dn_i = -(1/4) n_c.
            var ok = array<bool, 4>(px > 0u, px + 1u < w, py > 0u, py + 1u < h);
            var nb = array<u32, 4>(i - 1u, i + 1u, i - w, i + w);
            for (var j = 0u; j < 4u; j++) {
                if ok[j] {
                    let c = nb[j];
                    let kc = kv[c];
                    if kc.x > -0.5 {
                        g -= nrm[2u * c].xyz * (0.25 * k * sgn(kc.x - kc.y));
                    }
                }
            }
        }
        dn[i] = vec4<f32>(g, 0.0);
    }
    grad_sum(lid, f(q[5]) * x, q[2]);
}
