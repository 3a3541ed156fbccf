// The 1-D depth grid on the device (`Grid1D`, issue 22): n cells x c channels, u in [0, 1]
// at cell u (n - 1), clamped, linear. `zshape` = [n, c, points]; `u` the points' values.

@group(0) @binding(0) var<storage, read> zshape: array<u32>;
@group(0) @binding(1) var<storage, read> u: array<f32>;

// The two cells and the second's weight (`linear_tap.wgsl`).
fn ztap(u: f32) -> Axis {
    return linear_tap(u, zshape[0]);
}

struct ZAt {
    ok: bool,
    c: u32,
    p: u32,
    t: Axis,
}

// One invocation per point; ids wrap into y past 65,535 workgroups of 64.
fn zlocate(gid: vec3<u32>) -> ZAt {
    var a: ZAt;
    a.p = gid.x + gid.y * 65535u * 64u;
    a.c = zshape[1];
    a.ok = a.p < zshape[2];
    if a.ok {
        a.t = ztap(u[a.p]);
    }
    return a;
}
