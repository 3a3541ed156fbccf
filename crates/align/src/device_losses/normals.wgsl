// L_struct, step 1 (losses::structure): the normals of the depth and of the prior D0
// (uf_geom::depth_normals: central-difference tangents of the back-projected points), n at
// 2i and n0 at 2i + 1 with w = the cross product's length (0: no normal), and the count of
// pixels where both exist into scr[0]. q = [w, h].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dep: array<f32>;
@group(0) @binding(3) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> nrm: array<vec4<f32>>;

fn depth_at(j: u32, prior: bool) -> f32 {
    if prior {
        return geo[j].x;
    }
    return dep[j];
}

fn normal_at(i: u32, w: u32, prior: bool) -> vec4<f32> {
    let l = depth_at(i - 1u, prior);
    let r = depth_at(i + 1u, prior);
    let u = depth_at(i - w, prior);
    let d = depth_at(i + w, prior);
    if l <= 0.0 || r <= 0.0 || u <= 0.0 || d <= 0.0 {
        return vec4<f32>(0.0);
    }
    let tx = rays[i + 1u].xyz * r - rays[i - 1u].xyz * l;
    let ty = rays[i + w].xyz * d - rays[i - w].xyz * u;
    let c = cross(tx, ty);
    let len = length(c);
    if len <= 1e-12 {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(c / len, len);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let w = q[0];
    let h = q[1];
    var both = 0.0;
    if i < w * h {
        let x = i % w;
        let y = i / w;
        var n = vec4<f32>(0.0);
        var n0 = vec4<f32>(0.0);
        if x > 0u && y > 0u && x + 1u < w && y + 1u < h {
            n = normal_at(i, w, false);
            n0 = normal_at(i, w, true);
        }
        nrm[2u * i] = n;
        nrm[2u * i + 1u] = n0;
        if n.w > 0.0 && n0.w > 0.0 {
            both = 1.0;
        }
    }
    let c = wsum(lid, both);
    if lid == 0u && c > 0.0 {
        atomicAdd(&scr[0], u32(c));
    }
}
