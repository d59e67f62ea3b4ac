// k×k conv (k = 1 or 3, stride 1 or 2, padding k/2) over [C, H, W] f32 maps, with folded
// BatchNorm (bias), optional residual (the old value of dst) and ReLU.
//
// One workgroup (x: tile column, y: tile row, z: group of 8 output channels) computes an
// 8×8 tile of output pixels for 8 output channels; each of its 64 invocations owns one pixel
// and keeps 8 accumulators. Input channels are staged 8 at a time into workgroup memory (the
// input patch of the tile, and the 8×8 filters): 11.3 KiB, inside the 16 KiB of
// `Limits::default()`. Every output is written by exactly one invocation in a fixed summation
// order, so results are the same run to run.
//
// WT is the weight type: f32, or f16 (with `enable f16;`), always accumulated in f32. K and
// STRIDE are pipeline constants: one pipeline per (kernel size, stride), so the tap loops
// have fixed trip counts.

struct Params {
    c_in: u32, c_out: u32, h: u32, w: u32,
    oh: u32, ow: u32, k: u32, stride: u32,
    src_off: u32, dst_off: u32, w_off: u32, b_off: u32,
    flags: u32, pad0: u32, pad1: u32, pad2: u32,
}

override K: u32 = 3u;
override STRIDE: u32 = 1u;

const TILE: u32 = 8u;
const CO: u32 = 8u;
const CI: u32 = 8u;
// Patch side for stride 2 and k = 3: (TILE - 1) * 2 + 3.
const PATCH: u32 = 17u;
const RESIDUAL: u32 = 1u;
const RELU: u32 = 2u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> wts: array<WT>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

var<workgroup> xs: array<f32, 2312>; // CI * PATCH * PATCH
var<workgroup> ws: array<f32, 576>;  // CO * CI * 9

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let tx = wg.x;
    let ty = wg.y;
    let co0 = wg.z * CO;
    let lx = li % TILE;
    let ly = li / TILE;
    let ox = tx * TILE + lx;
    let oy = ty * TILE + ly;
    let kk = K * K;
    let pw = (TILE - 1u) * STRIDE + K;
    let iy0 = i32(ty * TILE * STRIDE) - i32(K / 2u);
    let ix0 = i32(tx * TILE * STRIDE) - i32(K / 2u);
    let plane = p.h * p.w;

    var acc = array<f32, 8>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (var ci0 = 0u; ci0 < p.c_in; ci0 += CI) {
        let n = CI * pw * pw;
        for (var i = li; i < n; i += 64u) {
            let c = i / (pw * pw);
            let r = i % (pw * pw);
            let py = r / pw;
            let px = r % pw;
            let iy = iy0 + i32(py);
            let ix = ix0 + i32(px);
            var v = 0.0;
            if (ci0 + c < p.c_in && iy >= 0 && ix >= 0 && iy < i32(p.h) && ix < i32(p.w)) {
                v = src[p.src_off + (ci0 + c) * plane + u32(iy) * p.w + u32(ix)];
            }
            xs[(c * PATCH + py) * PATCH + px] = v;
        }
        let nw = CO * CI * kk;
        for (var i = li; i < nw; i += 64u) {
            let co = i / (CI * kk);
            let r = i % (CI * kk);
            let c = r / kk;
            let t = r % kk;
            var v = 0.0;
            if (co0 + co < p.c_out && ci0 + c < p.c_in) {
                v = f32(wts[p.w_off + ((co0 + co) * p.c_in + ci0 + c) * kk + t]);
            }
            ws[(co * CI + c) * 9u + t] = v;
        }
        workgroupBarrier();
        let cn = min(CI, p.c_in - ci0);
        for (var c = 0u; c < cn; c++) {
            for (var ky = 0u; ky < K; ky++) {
                for (var kx = 0u; kx < K; kx++) {
                    let xv = xs[(c * PATCH + ly * STRIDE + ky) * PATCH + lx * STRIDE + kx];
                    let t = ky * K + kx;
                    for (var co = 0u; co < CO; co++) {
                        acc[co] = acc[co] + xv * ws[(co * CI + c) * 9u + t];
                    }
                }
            }
        }
        workgroupBarrier();
    }
    if (ox < p.ow && oy < p.oh) {
        for (var co = 0u; co < CO; co++) {
            if (co0 + co < p.c_out) {
                let idx = p.dst_off + (co0 + co) * p.oh * p.ow + oy * p.ow + ox;
                var v = acc[co] + bias[p.b_off + co0 + co];
                if ((p.flags & RESIDUAL) != 0u) {
                    v = v + dst[idx];
                }
                if ((p.flags & RELU) != 0u) {
                    v = max(v, 0.0);
                }
                dst[idx] = v;
            }
        }
    }
}
