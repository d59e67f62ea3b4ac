//! Gives the shared library a SONAME on ELF targets, so that a program linked against
//! `libkpbev_ffi.so` by path records `libkpbev_ffi.so` (not the build path) as its dependency.

fn main() {
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    let env = std::env::var("CARGO_CFG_TARGET_ENV").unwrap_or_default();
    if matches!(os.as_str(), "linux" | "android" | "freebsd" | "netbsd" | "openbsd") || env == "gnu" {
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libkpbev_ffi.so");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
