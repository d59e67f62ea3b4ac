// Nearest-neighbour ×2 upsampling of [C, H, W] f32 maps (the FPN's step up): one invocation
// per output element, flat index over a 2D dispatch of 256-wide workgroups.

struct Params {
    c: u32, h: u32, w: u32, src_off: u32,
    dst_off: u32, row: u32, pad0: u32, pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.y * p.row + gid.x;
    let ow = 2u * p.w;
    let oh = 2u * p.h;
    if (i >= p.c * oh * ow) {
        return;
    }
    let c = i / (oh * ow);
    let r = i % (oh * ow);
    let y = r / ow;
    let x = r % ow;
    dst[p.dst_off + i] = src[p.src_off + (c * p.h + y / 2u) * p.w + x / 2u];
}
