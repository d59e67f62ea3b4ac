//! `include/kpbev.h` is what cbindgen =0.29.4 makes of this crate with ffi/cbindgen.toml.
//! `KPBEV_BLESS=1 cargo test -p kpbev-ffi --test ffi header` rewrites it.

use std::path::Path;

fn generate() -> String {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("ffi/cbindgen.toml");
    // `with_src` parses src/lib.rs and its modules without running `cargo metadata`.
    let bindings =
        cbindgen::Builder::new().with_config(config).with_src(dir.join("src/lib.rs")).generate().expect("cbindgen");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("utf-8 header")
}

#[test]
fn header_matches_cbindgen_output() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../include/kpbev.h");
    let fresh = generate();
    if std::env::var_os("KPBEV_BLESS").is_some() {
        std::fs::write(&path, &fresh).expect("write include/kpbev.h");
        eprintln!("wrote {}", path.display());
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != fresh {
        let line = committed.lines().zip(fresh.lines()).position(|(a, b)| a != b);
        let line = line.unwrap_or_else(|| committed.lines().count().min(fresh.lines().count()));
        panic!(
            "include/kpbev.h differs from the cbindgen output (first at line {}: committed {:?}, generated {:?}); \
             regenerate with `KPBEV_BLESS=1 cargo test -p kpbev-ffi --test ffi header` and commit it",
            line + 1,
            committed.lines().nth(line).unwrap_or("<end>"),
            fresh.lines().nth(line).unwrap_or("<end>"),
        );
    }
}

#[test]
fn header_declares_the_contract() {
    let h = generate();
    for name in [
        "typedef struct kpbev_detector kpbev_detector;",
        "enum kpbev_status {",
        "typedef enum kpbev_status kpbev_status;",
        "typedef struct kpbev_capacities kpbev_capacities;",
        "typedef struct kpbev_pose kpbev_pose;",
        "typedef struct kpbev_radar_point kpbev_radar_point;",
        "typedef struct kpbev_detection kpbev_detection;",
        "struct kpbev_frame_stats {",
        "struct kpbev_stage_times {",
        "struct kpbev_model_info {",
        "KPBEV_PANIC = 11",
        "KPBEV_INTERNAL = 12",
        "uint32_t kpbev_version(void);",
        "const char *kpbev_status_str(uint32_t status);",
        "enum kpbev_status kpbev_arena_size(",
        "enum kpbev_status kpbev_init(",
        "enum kpbev_status kpbev_init_wgpu(",
        "enum kpbev_status kpbev_push_sweep(",
        "enum kpbev_status kpbev_detect(",
        "enum kpbev_status kpbev_reset(struct kpbev_detector *det);",
        "enum kpbev_status kpbev_class_name(",
        "enum kpbev_status kpbev_release(struct kpbev_detector *det);",
        "enum kpbev_status kpbev_frame_stats(",
        "enum kpbev_status kpbev_model_info(",
        "enum kpbev_status kpbev_set_clock(",
        "uint64_t (*now_ns)(void *ctx)",
        "enum kpbev_status kpbev_stage_times(",
        "enum kpbev_status kpbev_worst_case_sweep(",
        "#define KPBEV_LAYOUT_SPREAD 0",
        "#define KPBEV_LAYOUT_PACKED 1",
    ] {
        assert!(h.contains(name), "header lacks {name:?}");
    }
}
