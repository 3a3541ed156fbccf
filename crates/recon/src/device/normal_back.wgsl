// The normal term's gradient through the stencil to the expected depth, gathered per pixel
// j from its 4 neighbours' tangent gradients (`depth_normals_backward` as a gather), then
// to the depth sum and alpha (`normals::normal_terms_into`): added into dmaps. params: as
// `normal_terms.wgsl`.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read> rays: array<f32>;
@group(0) @binding(3) var<storage, read> tangents: array<f32>;
@group(0) @binding(4) var<storage, read_write> dmaps: array<f32>;

fn tan(i: u32, k: u32) -> vec3<f32> {
    return vec3<f32>(tangents[6u * i + k], tangents[6u * i + k + 1u], tangents[6u * i + k + 2u]);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let j = gid.x + gid.y * nw.x * 64u;
    let w = params[0];
    let h = params[1];
    let n = w * h;
    if j >= n {
        return;
    }
    let x = j % w;
    let y = j / w;
    // Pixel j is i + 1 of i = j - 1 (+dtx), i - 1 of i = j + 1 (-dtx), i + w of i = j - w
    // (+dty) and i - w of i = j + w (-dty).
    var t = vec3<f32>(0.0);
    if x > 0u {
        t += tan(j - 1u, 0u);
    }
    if x + 1u < w {
        t -= tan(j + 1u, 0u);
    }
    if y > 0u {
        t += tan(j - w, 3u);
    }
    if y + 1u < h {
        t -= tan(j + w, 3u);
    }
    let ge = dot(t, vec3<f32>(rays[3u * j], rays[3u * j + 1u], rays[3u * j + 2u]));
    let a = maps[3u * n + j];
    if a > 0.05 && ge != 0.0 {
        dmaps[4u * n + j] += ge / a;
        dmaps[3u * n + j] += -ge * maps[4u * n + j] / (a * a);
    }
}
