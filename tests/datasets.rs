//! Data from outside the repository (`../shared/datasets`, `../shared/reference`, the devkit
//! venv) that tests need: one rule for all of them. When it is absent a test skips, printing
//! `skipping: … is absent`, except under CI (the `CI` environment variable set), where an
//! absence is a failure, so that a CI run can not pass by skipping.
//!
//! Shared by the integration tests (through `tests/common.rs`) and the C API's tests
//! (`ffi/tests/common.rs`), which include this file by path.

use std::path::{Path, PathBuf};

/// `found`, or, when it is None, a panic under CI and `skipping: {what} is absent` on stderr
/// elsewhere (the caller then returns early).
pub fn require<T>(found: Option<T>, what: &str) -> Option<T> {
    if found.is_none() {
        if std::env::var_os("CI").is_some() {
            panic!("CI is set but {what} is absent: under CI a test that needs it fails instead of skipping");
        }
        eprintln!("skipping: {what} is absent");
    }
    found
}

/// `sub` of the datasets folder, if it exists: `$KPBEV_DATASETS/{sub}` when that variable is
/// set (and only then, as `kpbev::astyx::default_root`), else `../shared/datasets/{sub}` next
/// to the workspace; absent, it goes through [`require`].
pub fn dataset(sub: &str) -> Option<PathBuf> {
    let p = match std::env::var_os("KPBEV_DATASETS") {
        Some(d) => PathBuf::from(d).join(sub),
        None => {
            let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
            // The workspace root: this crate's folder or, for a member (ffi/), its parent.
            let root = crate_dir.ancestors().find(|a| a.join("Cargo.lock").is_file()).unwrap_or(crate_dir);
            root.join("../shared/datasets").join(sub)
        }
    };
    let what = format!("{} (dataset {sub})", p.display());
    require(p.exists().then_some(p), &what)
}

/// The Astyx HiRes2019 root (`kpbev::astyx::default_root`); absent, it goes through [`require`].
pub fn astyx_root() -> Option<PathBuf> {
    require(kpbev::astyx::default_root(), "../shared/datasets/astyx-hires2019 (or $KPBEV_DATASETS/astyx-hires2019)")
}
