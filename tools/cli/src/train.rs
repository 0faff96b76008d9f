//! `vigil train`: the real trainer, which is PyTorch (`tools/train`), started through its one
//! reproducible entry point `tools/train/reproduce.sh`. This command finds the script and a
//! Python that has PyTorch, says what is missing when something is, and passes the run's
//! settings on as the script's environment.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::Args;

/// `vigil train` options (each maps to one variable of `reproduce.sh`).
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Python with tools/train/requirements.txt installed (default: $VIGIL_PYTHON, else
    /// python3).
    #[arg(long, value_name = "PATH")]
    pub python: Option<PathBuf>,
    /// Directory for the datasets and checkpoints (gigabytes; keep it outside the repository).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Epochs to train (the script's default when not given).
    #[arg(long)]
    pub epochs: Option<u32>,
    /// Continue the run in DATA from its last finished epoch.
    #[arg(long)]
    pub resume: bool,
}

/// The repository holding `tools/train/reproduce.sh`: the current directory or one above it,
/// else the one above the config file's directory.
fn repo_root(config: &Path) -> Option<PathBuf> {
    let has = |d: &Path| d.join("tools/train/reproduce.sh").is_file();
    let cwd = std::env::current_dir().ok()?;
    if let Some(d) = cwd.ancestors().find(|d| has(d)) {
        return Some(d.to_path_buf());
    }
    let cfg_dir = std::fs::canonicalize(config).ok()?.parent()?.to_path_buf();
    cfg_dir.ancestors().find(|d| has(d)).map(Path::to_path_buf)
}

/// Run the trainer; its exit code becomes ours (0 on success).
pub fn train(config: &Path, args: &TrainArgs) -> Result<u8> {
    let root = repo_root(config).context(
        "tools/train/reproduce.sh not found above the current directory or the config file: \
         run `vigil train` from the vigil repository",
    )?;
    let python = args
        .python
        .clone()
        .or_else(|| std::env::var_os("VIGIL_PYTHON").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("python3"));
    let probe = Command::new(&python)
        .args(["-c", "import torch, numpy, safetensors"])
        .output();
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(_) | Err(_) => bail!(
            "{} cannot import torch, numpy and safetensors. Install them once with\n  \
             python3 -m venv ~/venv && ~/venv/bin/pip install -r {}\n\
             and run `vigil train --python ~/venv/bin/python` (or set VIGIL_PYTHON)",
            python.display(),
            root.join("tools/train/requirements.txt").display()
        ),
    }
    let mut cmd = Command::new("bash");
    cmd.arg(root.join("tools/train/reproduce.sh"))
        .current_dir(&root)
        .env("PY", &python);
    if let Some(d) = &args.data {
        cmd.env("DATA", d);
    }
    if let Some(e) = args.epochs {
        cmd.env("EPOCHS", e.to_string());
    }
    if args.resume {
        cmd.env("RESUME", "1");
    }
    let status = cmd.status().context("starting tools/train/reproduce.sh")?;
    if status.success() {
        Ok(crate::exit::OK)
    } else {
        bail!("tools/train/reproduce.sh failed ({status})")
    }
}
