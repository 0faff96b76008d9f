//! Scenario suites: TOML files in `config/suites/` naming a split, the types and how many
//! scenarios of each. Seeds are derived from (split, type, index) so the splits can never
//! share a scenario: the split occupies the top bits of every seed.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::scenario::{self, DT, Scenario, ScenarioError, ScenarioType};

/// The seed namespaces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    fn code(self) -> u32 {
        match self {
            Split::Train => 1,
            Split::Val => 2,
            Split::Test => 3,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// Largest scenario index within one (split, type).
pub const MAX_INDEX: u32 = (1 << 20) - 1;

/// The seed of scenario `index` of `kind` in `split`: split in bits 28–31, type in 20–27,
/// index in 0–19. Disjoint across splits by construction.
pub fn seed(split: Split, kind: ScenarioType, index: u32) -> u32 {
    (split.code() << 28) | ((kind.index() as u32) << 20) | (index & MAX_INDEX)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    split: Split,
    #[serde(default)]
    description: Option<String>,
    /// Seconds after the warm-up (15 for evaluation).
    #[serde(default = "default_duration")]
    duration: f64,
    per_type: u32,
    /// Type names; all 14 when absent.
    #[serde(default)]
    types: Option<Vec<String>>,
    /// First scenario index of each type (to make a suite of other seeds of a split).
    #[serde(default)]
    first_index: u32,
}

fn default_duration() -> f64 {
    15.0
}

/// One scenario of a suite, before generation.
#[derive(Debug, Clone)]
pub struct Entry {
    pub kind: ScenarioType,
    pub index: u32,
    pub seed: u32,
}

/// A loaded suite.
#[derive(Debug, Clone)]
pub struct Suite {
    pub name: String,
    pub split: Split,
    pub description: String,
    pub ticks: usize,
    pub entries: Vec<Entry>,
    pub path: PathBuf,
}

/// A suite that cannot be loaded; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    #[error("suite `{name}`: no file {path} (suites live in {dir}; give a name there or a path)")]
    NotFound {
        name: String,
        path: PathBuf,
        dir: PathBuf,
    },
    #[error("reading suite {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("suite {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("suite {path}: unknown scenario type `{name}` (known: {known})")]
    UnknownType {
        path: PathBuf,
        name: String,
        known: String,
    },
    #[error("suite {path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

impl Suite {
    /// The entries a run covers: those of `types` (every type when empty), the first `limit`.
    pub fn select(&self, types: &[String], limit: Option<usize>) -> anyhow::Result<Vec<usize>> {
        let mut filter = vec![];
        for t in types {
            let Some(k) = ScenarioType::from_name(t) else {
                anyhow::bail!(
                    "--types: unknown scenario type `{t}` (known: {})",
                    ScenarioType::ALL
                        .iter()
                        .map(|t| t.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            filter.push(k);
        }
        let mut idx: Vec<usize> = (0..self.entries.len())
            .filter(|&k| filter.is_empty() || filter.contains(&self.entries[k].kind))
            .collect();
        if let Some(n) = limit {
            idx.truncate(n);
        }
        if idx.is_empty() {
            anyhow::bail!("suite `{}`: no scenario selected", self.name);
        }
        Ok(idx)
    }

    /// Load suite `name_or_path`: an existing file, or `<suites_dir>/<name>.toml`.
    pub fn load(name_or_path: &str, suites_dir: &Path) -> Result<Suite, SuiteError> {
        let direct = PathBuf::from(name_or_path);
        let path = if direct.is_file() {
            direct
        } else {
            let p = suites_dir.join(format!("{name_or_path}.toml"));
            if !p.is_file() {
                return Err(SuiteError::NotFound {
                    name: name_or_path.into(),
                    path: p,
                    dir: suites_dir.into(),
                });
            }
            p
        };
        let text = std::fs::read_to_string(&path).map_err(|source| SuiteError::Io {
            path: path.clone(),
            source,
        })?;
        Self::parse(&text, &path)
    }

    /// Parse suite text (`path` only names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Suite, SuiteError> {
        let f: SuiteFile = toml::from_str(text).map_err(|e| SuiteError::Parse {
            path: path.into(),
            message: e.to_string().trim().to_string(),
        })?;
        let invalid = |message: String| SuiteError::Invalid {
            path: path.into(),
            message,
        };
        if !(f.duration > 0.0 && f.duration <= 600.0) {
            return Err(invalid(format!(
                "duration = {}: must be in (0, 600] seconds",
                f.duration
            )));
        }
        if f.per_type == 0 {
            return Err(invalid(
                "per_type = 0: a suite needs at least one scenario per type".into(),
            ));
        }
        if f.first_index as u64 + f.per_type as u64 > MAX_INDEX as u64 + 1 {
            return Err(invalid(format!(
                "first_index + per_type exceeds {}",
                MAX_INDEX + 1
            )));
        }
        let types = match &f.types {
            None => ScenarioType::ALL.to_vec(),
            Some(names) => names
                .iter()
                .map(|n| {
                    ScenarioType::from_name(n).ok_or_else(|| SuiteError::UnknownType {
                        path: path.into(),
                        name: n.clone(),
                        known: ScenarioType::ALL
                            .iter()
                            .map(|t| t.name())
                            .collect::<Vec<_>>()
                            .join(", "),
                    })
                })
                .collect::<Result<Vec<_>, _>>()?,
        };
        let mut entries = vec![];
        for &kind in &types {
            for i in 0..f.per_type {
                let index = f.first_index + i;
                entries.push(Entry {
                    kind,
                    index,
                    seed: seed(f.split, kind, index),
                });
            }
        }
        Ok(Suite {
            name: f.name,
            split: f.split,
            description: f.description.unwrap_or_default(),
            ticks: (f.duration / DT).round() as usize,
            entries,
            path: path.into(),
        })
    }

    /// Generate scenario `k` of the suite.
    pub fn scenario(&self, k: usize) -> Result<Scenario, ScenarioError> {
        let e = &self.entries[k];
        scenario::generate(
            e.kind,
            e.seed,
            k as u32,
            format!("{}/{}/{:03}", self.name, e.kind.name(), e.index),
            self.ticks,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn suites_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/suites")
    }

    #[test]
    fn shipped_suites_load_and_splits_are_disjoint() {
        let val = Suite::load("val", &suites_dir()).unwrap();
        let train = Suite::load("train", &suites_dir()).unwrap();
        assert_eq!(val.ticks, 150);
        for t in ScenarioType::ALL {
            assert!(val.entries.iter().filter(|e| e.kind == t).count() >= 10);
        }
        let vs: std::collections::BTreeSet<u32> = val.entries.iter().map(|e| e.seed).collect();
        assert!(train.entries.iter().all(|e| !vs.contains(&e.seed)));
        // Any train index, not just the ones in the file.
        for t in ScenarioType::ALL {
            for i in [0, 1, 999, MAX_INDEX] {
                assert!(!vs.contains(&seed(Split::Train, t, i)));
            }
        }
    }

    #[test]
    fn bad_suites_name_the_problem() {
        let p = Path::new("x.toml");
        let e = Suite::parse(
            "name = 'x'\nsplit = 'val'\nper_type = 1\ntypes = ['flying']",
            p,
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("unknown scenario type `flying`"),
            "{e}"
        );
        let e = Suite::parse("name = 'x'\nsplit = 'dev'\nper_type = 1", p).unwrap_err();
        assert!(e.to_string().contains("x.toml"), "{e}");
        let e = Suite::parse("name = 'x'\nsplit = 'val'\nper_type = 1\nbogus = 2", p).unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = Suite::load("no_such_suite", &suites_dir()).unwrap_err();
        assert!(e.to_string().contains("no_such_suite"), "{e}");
    }
}
