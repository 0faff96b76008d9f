//! What the multi-process tests of this package share: the repository root, the `vigil`
//! binary of the same build, scratch directories and running `vigil commonroad`.
//!
//! Cargo builds this package's tests but not the `vigil` binary of the cli package, so the
//! binary is the one of the same build: `VIGIL_EXE` when set, else `vigil` in the target
//! directory the test runs from. Build it first (`cargo build --release`); a workspace run
//! (`cargo nextest run --workspace --release`) builds it anyway.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `target/<profile>/deps/<test>-<hash>` → `target/<profile>/vigil`.
pub fn vigil_exe() -> PathBuf {
    if let Some(p) = std::env::var_os("VIGIL_EXE") {
        return PathBuf::from(p);
    }
    let me = std::env::current_exe().expect("the test's own path");
    let exe = me
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join("vigil"))
        .expect("target/<profile>/");
    assert!(
        exe.is_file(),
        "{} does not exist: build the binary of this profile first (`cargo build --release`), or set VIGIL_EXE",
        exe.display()
    );
    exe
}

/// A fresh scratch directory of one test (removed when the test passes).
pub fn scratch(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "vigil-commonroad-test-{}-{test}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `vigil commonroad ARGS` from the repository root, quiet logs.
pub fn commonroad(args: &[&str]) -> Output {
    Command::new(vigil_exe())
        .current_dir(root())
        .env_remove("RUST_LOG")
        .env_remove("VIGIL_IPC_PREFIX")
        .args(["commonroad", "--set", "log.level=warn"])
        .args(args)
        .output()
        .expect("running vigil")
}
