//! Shipped suites of real CommonRoad scenes: a directory of files and a `manifest.tsv` that
//! names each file's source (recording campaign), where it came from (repository, commit,
//! path, licence) and its SHA-256, so a damaged or swapped file is named before it is driven.
//!
//! `real` is every scene of `<dir>/real`; `real-ci` the rows whose `ci` column is `yes`, one
//! or two per source, short enough for CI.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use thiserror::Error;

/// One scene of a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteScene {
    pub source: String,
    pub path: PathBuf,
    pub ci: bool,
}

/// A suite read from its manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct Suite {
    pub name: String,
    pub scenes: Vec<SuiteScene>,
}

/// Why a suite could not be read.
#[derive(Debug, Error)]
pub enum SuiteError {
    #[error("--suite {0}: the known suites are `real` and `real-ci`")]
    Unknown(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {problem}")]
    Manifest {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    #[error(
        "{path}: SHA-256 is {got}, the manifest says {want}: the file is not the one the suite ships"
    )]
    Checksum {
        path: PathBuf,
        got: String,
        want: String,
    },
}

/// The columns a manifest must have.
const COLUMNS: [&str; 4] = ["source", "file", "sha256", "ci"];

impl Suite {
    /// Reads suite `name` under `dir` and checks every file's checksum.
    pub fn load(dir: &Path, name: &str) -> Result<Self, SuiteError> {
        let (sub, ci_only) = match name {
            "real" => ("real", false),
            "real-ci" => ("real", true),
            _ => return Err(SuiteError::Unknown(name.to_string())),
        };
        let root = dir.join(sub);
        let manifest = root.join("manifest.tsv");
        let text = std::fs::read_to_string(&manifest).map_err(|source| SuiteError::Io {
            path: manifest.clone(),
            source,
        })?;
        let bad = |line: usize, problem: String| SuiteError::Manifest {
            path: manifest.clone(),
            line,
            problem,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, head) = lines.next().ok_or_else(|| bad(1, "empty".into()))?;
        let head: Vec<&str> = head.split('\t').collect();
        let mut col = [0usize; 4];
        for (c, want) in col.iter_mut().zip(COLUMNS) {
            *c = head
                .iter()
                .position(|h| *h == want)
                .ok_or_else(|| bad(1, format!("no `{want}` column")))?;
        }
        let mut scenes = vec![];
        for (i, l) in lines {
            let f: Vec<&str> = l.split('\t').collect();
            let get = |c: usize| {
                f.get(col[c])
                    .copied()
                    .ok_or_else(|| bad(i + 1, format!("no `{}` field", COLUMNS[c])))
            };
            let (source, file, sha, ci) = (get(0)?, get(1)?, get(2)?, get(3)?);
            if file.contains("..") || Path::new(file).is_absolute() {
                return Err(bad(
                    i + 1,
                    format!("`{file}` is not a path inside the suite"),
                ));
            }
            let ci = match ci {
                "yes" => true,
                "no" => false,
                other => return Err(bad(i + 1, format!("ci `{other}`: expected yes or no"))),
            };
            if ci_only && !ci {
                continue;
            }
            let path = root.join(file);
            let bytes = std::fs::read(&path).map_err(|source| SuiteError::Io {
                path: path.clone(),
                source,
            })?;
            let got = hex(&Sha256::digest(&bytes));
            if !got.eq_ignore_ascii_case(sha) {
                return Err(SuiteError::Checksum {
                    path,
                    got,
                    want: sha.to_string(),
                });
            }
            scenes.push(SuiteScene {
                source: source.to_string(),
                path,
                ci,
            });
        }
        Ok(Self {
            name: name.to_string(),
            scenes,
        })
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vigil_suite_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("real/a")).unwrap();
        d
    }

    #[test]
    fn reads_selects_and_checks() {
        let d = scratch("ok");
        std::fs::write(d.join("real/a/x.xml"), "x").unwrap();
        std::fs::write(d.join("real/a/y.xml"), "y").unwrap();
        let sha = |s: &str| hex(&Sha256::digest(s.as_bytes()));
        let m = format!(
            "source\tfile\tsha256\tci\trepo\na\ta/x.xml\t{}\tyes\tr\na\ta/y.xml\t{}\tno\tr\n",
            sha("x"),
            sha("y")
        );
        std::fs::write(d.join("real/manifest.tsv"), &m).unwrap();
        assert_eq!(Suite::load(&d, "real").unwrap().scenes.len(), 2);
        let ci = Suite::load(&d, "real-ci").unwrap();
        assert_eq!(ci.scenes.len(), 1);
        assert!(ci.scenes[0].path.ends_with("a/x.xml"));
        // A changed file is named.
        std::fs::write(d.join("real/a/y.xml"), "z").unwrap();
        let e = Suite::load(&d, "real").unwrap_err().to_string();
        assert!(e.contains("y.xml") && e.contains("SHA-256"), "{e}");
        assert!(matches!(
            Suite::load(&d, "val"),
            Err(SuiteError::Unknown(_))
        ));
        std::fs::write(d.join("real/manifest.tsv"), "source\tfile\tci\n").unwrap();
        let e = Suite::load(&d, "real").unwrap_err().to_string();
        assert!(e.contains("sha256"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
