// L_struct, step 4: dL/dD through the normals (uf_geom::depth_normals_backward), gathered:
// pixel j collects from the four normals whose central differences it enters; then the
// optional depth-gradient L1 between forward differences of D and D0, its value into
// sums[slot]; all times the loss weight, added into the depth gradient.
// q = [w, h, slot, weight, w_depth_grad].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dep: array<f32>;
@group(0) @binding(4) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> nrm: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> dn: array<vec4<f32>>;

fn pt(j: u32) -> vec3<f32> {
    return rays[j].xyz * dep[j];
}

// dL/d(unnormalised cross product) of normal s (zero where s has none).
fn dc_of(s: u32) -> vec3<f32> {
    let n = nrm[2u * s];
    if n.w <= 0.0 {
        return vec3<f32>(0.0);
    }
    let d = dn[s].xyz;
    return (d - n.xyz * dot(n.xyz, d)) / n.w;
}

// (D_b - D_a) - (D0_b - D0_a)
fn rdiff(a: u32, b: u32) -> f32 {
    return (dep[b] - dep[a]) - (geo[b].x - geo[a].x);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let w = q[0];
    let h = q[1];
    let weight = f(q[3]);
    var x = 0.0;
    if i < w * h {
        let px = i % w;
        let py = i / w;
        let r = rays[i].xyz;
        var g = 0.0;
        // Normal s = i - 1 has tx = p(i) - p(s - 1): d/dD_i = (ty_s x dc_s) . r_i.
        if px > 0u {
            let s = i - 1u;
            let dc = dc_of(s);
            g += dot(cross(pt(s + w) - pt(s - w), dc), r);
        }
        if px + 1u < w {
            let s = i + 1u;
            let dc = dc_of(s);
            g -= dot(cross(pt(s + w) - pt(s - w), dc), r);
        }
        // Normal s = i - w has ty = p(i) - p(s - w): d/dD_i = (dc_s x tx_s) . r_i.
        if py > 0u {
            let s = i - w;
            let dc = dc_of(s);
            g += dot(cross(dc, pt(s + 1u) - pt(s - 1u)), r);
        }
        if py + 1u < h {
            let s = i + w;
            let dc = dc_of(s);
            g -= dot(cross(dc, pt(s + 1u) - pt(s - 1u)), r);
        }
        g *= weight;
        let wdg = f(q[4]);
        if wdg > 0.0 {
            let k = wdg / f32((w - 1u) * h + w * (h - 1u));
            // The pairs that start here carry the value; every pair touching i its gradient.
            if px + 1u < w {
                let d = rdiff(i, i + 1u);
                x += k * abs(d);
                g -= weight * k * sgn(d);
            }
            if py + 1u < h {
                let d = rdiff(i, i + w);
                x += k * abs(d);
                g -= weight * k * sgn(d);
            }
            if px > 0u {
                g += weight * k * sgn(rdiff(i - 1u, i));
            }
            if py > 0u {
                g += weight * k * sgn(rdiff(i - w, i));
            }
        }
        gd_add(i, g);
    }
    grad_sum(lid, weight * x, q[2]);
}
