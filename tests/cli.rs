//! The `vigil` binary's command line: subcommands listed, config errors named, unbuilt
//! subcommands refuse to pretend.

use std::process::Command;

fn vigil() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vigil"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    c.env_remove("RUST_LOG").env_remove("VIGIL_IPC_PREFIX");
    c
}

fn tmp_config(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn help_lists_every_subcommand() {
    let out = vigil().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for sub in [
        "run",
        "encoder",
        "planner",
        "monitor",
        "sim",
        "dataset",
        "train",
        "bench",
        "fault",
        "ablation",
        "commonroad",
    ] {
        assert!(
            text.lines().any(|l| l.trim_start().starts_with(sub)),
            "--help lacks {sub}:\n{text}"
        );
        let out = vigil().args([sub, "--help"]).output().unwrap();
        assert!(out.status.success(), "{sub} --help failed");
    }
}

#[test]
fn unknown_key_exits_nonzero_naming_it() {
    let cfg = tmp_config(
        "unknown.toml",
        "[scheduling]\nmode = \"adaptive\"\nt_plna = 2.0\n",
    );
    let out = vigil()
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scheduling.t_plna"), "{err}");
}

#[test]
fn out_of_range_value_exits_nonzero_naming_it() {
    let cfg = tmp_config("range.toml", "[scheduling]\nt_safe = 0.1\nt_plan = 0.35\n");
    let out = vigil()
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scheduling.t_plan"), "{err}");

    let out = vigil()
        .args(["run", "--set", "planner.tau0=-3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("planner.tau0"));
}

#[test]
fn missing_config_file_is_named() {
    let out = vigil()
        .args(["run", "--config", "/nonexistent/vigil.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/vigil.toml"));
}
