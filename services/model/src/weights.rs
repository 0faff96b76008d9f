//! The parameters: the architecture's tensor table, loading and checking `model.safetensors` +
//! `model.json`, and random weights for tests and benchmarks.
//!
//! The encoder writes the backbone output straight into a fixed-size `SceneSnapshot`, so a model
//! whose dimensions disagree with `vigil_interfaces::caps` must be refused at start, not
//! discovered as garbage at run time: every dimension of `model.json` is checked against caps,
//! and every tensor's name, dtype and shape against [`architecture`] (the table of `MODEL.md`).
//! Every error names the file, the key or the tensor; nothing here panics on a bad file.

#![forbid(unsafe_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use thiserror::Error;
use vigil_interfaces::caps::*;

/// Attention heads of every Block (a model constant, not a wire capacity).
pub const HEADS: usize = 4;
/// Width of one head.
pub const HEAD_DIM: usize = HIDDEN / HEADS;
/// Newest format version of `model.json` this loader reads (1: the v1 network; 2: adds the
/// version-dependent decoder settings `sv_chunks` and `decode`, see `MODEL.md` "v2"; 3: adds
/// `monitor_chunks`, the horizon whose SV confidence is trained, see `MODEL.md` "v3").
pub const VERSION: u32 = 3;

const _: () = assert!(
    HIDDEN.is_multiple_of(HEADS) && HEAD_DIM == 16,
    "MODEL.md scales scores by 1/4 = 1/sqrt(16)"
);
const _: () = assert!(
    HIDDEN.is_multiple_of(16),
    "the kernels work on whole 8-lane blocks, heads of 16"
);

/// Errors loading or checking a model.
#[derive(Debug, Error)]
pub enum LoadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a valid model.json: {detail}")]
    Json { path: PathBuf, detail: String },
    #[error("model.json: version {found}, this loader reads versions 1 to {VERSION}")]
    Version { found: u32 },
    #[error("model.json: `{key}` is {found}, expected {expected}")]
    Setting {
        key: &'static str,
        found: String,
        expected: &'static str,
    },
    #[error("model.json: `{key}` is {found}, but vigil_interfaces::caps requires {expected}")]
    Dimension {
        key: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("model.json: tensor table: {detail}")]
    TensorTable { detail: String },
    #[error("{path}: not a valid safetensors file: {detail}")]
    Safetensors { path: PathBuf, detail: String },
    #[error("tensor `{name}` is missing")]
    MissingTensor { name: String },
    #[error("tensor `{name}` is not part of the architecture")]
    UnexpectedTensor { name: String },
    #[error("tensor `{name}` has dtype {found}, expected F32")]
    Dtype { name: String, found: String },
    #[error("tensor `{name}` has shape {found:?}, expected {expected:?}")]
    Shape {
        name: String,
        found: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("tensor `{name}` holds a non-finite value")]
    NonFinite { name: String },
}

/// Which surrounding vehicles the decoder decodes (`model.json` `decode`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decode {
    /// Every SV (v1).
    #[default]
    All,
    /// Only the ego's neighbours `aa_index[0][..]` (≤ `K_AA`); every other SV is held at
    /// constant velocity as a fixed input (v2).
    EgoNeighbours,
}

fn default_sv_chunks() -> usize {
    CHUNKS
}

fn is_default_sv_chunks(c: &usize) -> bool {
    *c == CHUNKS
}

fn is_default_decode(d: &Decode) -> bool {
    *d == Decode::All
}

fn default_decode_neighbours() -> usize {
    K_AA
}

fn is_default_decode_neighbours(n: &usize) -> bool {
    *n == K_AA
}

fn is_zero(c: &usize) -> bool {
    *c == 0
}

fn is_default_features(r: &crate::features::Rules) -> bool {
    *r == crate::features::Rules::V1
}

/// `model.json`: the dimensions the weights were trained with, the tensor table and provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    pub version: u32,
    /// Chunks for which SV rows are decoded (v1: `CHUNKS`, v2: 6 = 3 s); after them an SV
    /// moves on at its last decoded chunk displacement. Absent in v1 files.
    #[serde(
        default = "default_sv_chunks",
        skip_serializing_if = "is_default_sv_chunks"
    )]
    pub sv_chunks: usize,
    /// The decoded SV set (v1: all, v2: the ego's neighbours). Absent in v1 files.
    #[serde(default, skip_serializing_if = "is_default_decode")]
    pub decode: Decode,
    /// With `decode = ego_neighbours`: only the first this many entries of the ego's ranked
    /// neighbour list are decoded (1 ..= `K_AA`; absent = all `K_AA`). The others are held at
    /// constant velocity like every SV outside the list.
    #[serde(
        default = "default_decode_neighbours",
        skip_serializing_if = "is_default_decode_neighbours"
    )]
    pub decode_neighbours: usize,
    /// v3: the monitor's horizon in chunks (6 = 3 s). The SV confidence (`dec.sv_conf`) on the
    /// hidden state after that many chunks was trained against labels at that horizon, so
    /// `Model::decode_cmp_chunks(…, monitor_chunks, …)`'s logits are a confidence *at the
    /// monitor's horizon*. 0 (absent, v1/v2): no such training.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub monitor_chunks: usize,
    /// The featurisation rules the model was trained on (`features::Rules`); absent = v1, the
    /// rules every file written before the key existed was trained on. Any version may set it
    /// (a v1 network trained on v2 features is a legitimate experiment).
    #[serde(default, skip_serializing_if = "is_default_features")]
    pub features: crate::features::Rules,
    pub hidden: usize,
    pub heads: usize,
    pub modes: usize,
    pub agents: usize,
    pub history: usize,
    pub horizon: usize,
    pub chunk: usize,
    pub lanes: usize,
    pub route: usize,
    pub obstacles: usize,
    pub k_aa: usize,
    pub k_la: usize,
    pub k_obs: usize,
    pub agent_attr: usize,
    pub lane_attr: usize,
    pub route_attr: usize,
    /// Name → shape of every tensor of `model.safetensors`.
    pub tensors: BTreeMap<String, Vec<usize>>,
    /// Provenance (samples, epochs, seed, commit, validation metrics); not interpreted here.
    #[serde(default)]
    pub train: serde_json::Value,
}

impl ModelConfig {
    /// The configuration this build expects: caps' dimensions and [`architecture`]'s table.
    pub fn expected() -> Self {
        Self {
            version: 1,
            sv_chunks: CHUNKS,
            decode: Decode::All,
            decode_neighbours: K_AA,
            monitor_chunks: 0,
            features: crate::features::Rules::V1,
            hidden: HIDDEN,
            heads: HEADS,
            modes: MODES,
            agents: MODEL_AGENTS,
            history: HISTORY,
            horizon: HORIZON,
            chunk: CHUNK,
            lanes: MODEL_LANES,
            route: MODEL_ROUTE,
            obstacles: MODEL_OBSTACLES,
            k_aa: K_AA,
            k_la: K_LA,
            k_obs: K_OBS,
            agent_attr: AGENT_ATTR,
            lane_attr: LANE_ATTR,
            route_attr: ROUTE_ATTR,
            tensors: architecture().into_iter().collect(),
            train: serde_json::Value::Null,
        }
    }

    /// The v2 settings (`MODEL.md` "v2"): SV horizon 6 chunks (3 s), only the ego's
    /// neighbours decoded. Dimensions and tensors as v1.
    pub fn v2() -> Self {
        Self {
            version: 2,
            sv_chunks: 6,
            decode: Decode::EgoNeighbours,
            ..Self::expected()
        }
    }

    /// The v3 settings (`MODEL.md` "v3"): SVs decoded over the whole horizon but only the ego's
    /// neighbours, the SV confidence also trained at the monitor's 3 s (`monitor_chunks` 6),
    /// the v2 feature rules. Dimensions and tensors as v1.
    pub fn v3() -> Self {
        Self {
            version: 3,
            sv_chunks: CHUNKS,
            decode: Decode::EgoNeighbours,
            monitor_chunks: 6,
            features: crate::features::Rules::V2,
            ..Self::expected()
        }
    }

    /// Every dimension against caps, the settings against the version, then the tensor table
    /// against the architecture.
    pub fn check(&self) -> Result<(), LoadError> {
        if !(1..=VERSION).contains(&self.version) {
            return Err(LoadError::Version {
                found: self.version,
            });
        }
        if !(1..=CHUNKS).contains(&self.sv_chunks) {
            return Err(LoadError::Setting {
                key: "sv_chunks",
                found: self.sv_chunks.to_string(),
                expected: "1 ..= 16 (CHUNKS)",
            });
        }
        if self.version == 1 && (self.sv_chunks != CHUNKS || self.decode != Decode::All) {
            return Err(LoadError::Setting {
                key: "version",
                found: "1 with v2 settings (sv_chunks / decode)".into(),
                expected: "2 for a file that sets sv_chunks or decode",
            });
        }
        if !(1..=K_AA).contains(&self.decode_neighbours)
            || (self.decode_neighbours != K_AA && self.decode != Decode::EgoNeighbours)
        {
            return Err(LoadError::Setting {
                key: "decode_neighbours",
                found: format!("{} with decode {:?}", self.decode_neighbours, self.decode),
                expected: "1 ..= 8 (K_AA), and a value below 8 only with decode = ego_neighbours",
            });
        }
        if self.version < 3 && self.monitor_chunks != 0 {
            return Err(LoadError::Setting {
                key: "version",
                found: format!("{} with monitor_chunks", self.version),
                expected: "3 for a file that sets monitor_chunks",
            });
        }
        if self.version == 3 && !(1..=CHUNKS).contains(&self.monitor_chunks) {
            return Err(LoadError::Setting {
                key: "monitor_chunks",
                found: self.monitor_chunks.to_string(),
                expected: "1 ..= 16 (CHUNKS) in a version-3 file",
            });
        }
        let dims: [(&'static str, usize, usize); 16] = [
            ("hidden", self.hidden, HIDDEN),
            ("heads", self.heads, HEADS),
            ("modes", self.modes, MODES),
            ("agents", self.agents, MODEL_AGENTS),
            ("history", self.history, HISTORY),
            ("horizon", self.horizon, HORIZON),
            ("chunk", self.chunk, CHUNK),
            ("lanes", self.lanes, MODEL_LANES),
            ("route", self.route, MODEL_ROUTE),
            ("obstacles", self.obstacles, MODEL_OBSTACLES),
            ("k_aa", self.k_aa, K_AA),
            ("k_la", self.k_la, K_LA),
            ("k_obs", self.k_obs, K_OBS),
            ("agent_attr", self.agent_attr, AGENT_ATTR),
            ("lane_attr", self.lane_attr, LANE_ATTR),
            ("route_attr", self.route_attr, ROUTE_ATTR),
        ];
        for (key, found, expected) in dims {
            if found != expected {
                return Err(LoadError::Dimension {
                    key,
                    found,
                    expected,
                });
            }
        }
        let arch: BTreeMap<String, Vec<usize>> = architecture().into_iter().collect();
        for (name, shape) in &arch {
            match self.tensors.get(name) {
                None => {
                    return Err(LoadError::TensorTable {
                        detail: format!("tensor `{name}` is missing"),
                    });
                }
                Some(s) if s != shape => {
                    return Err(LoadError::TensorTable {
                        detail: format!("tensor `{name}` has shape {s:?}, expected {shape:?}"),
                    });
                }
                Some(_) => {}
            }
        }
        if let Some(name) = self.tensors.keys().find(|n| !arch.contains_key(*n)) {
            return Err(LoadError::TensorTable {
                detail: format!("tensor `{name}` is not part of the architecture"),
            });
        }
        Ok(())
    }
}

/// One parameter tensor, f32, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Every parameter by its PyTorch `state_dict` name, plus the configuration they came with.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    pub config: ModelConfig,
    pub tensors: BTreeMap<String, Tensor>,
}

fn linear(v: &mut Vec<(String, Vec<usize>)>, p: &str, inp: usize, out: usize) {
    v.push((format!("{p}.weight"), vec![out, inp]));
    v.push((format!("{p}.bias"), vec![out]));
}

fn norm(v: &mut Vec<(String, Vec<usize>)>, p: &str) {
    v.push((format!("{p}.weight"), vec![HIDDEN]));
    v.push((format!("{p}.bias"), vec![HIDDEN]));
}

fn mlp(v: &mut Vec<(String, Vec<usize>)>, p: &str, inp: usize) {
    linear(v, &format!("{p}.0"), inp, HIDDEN);
    norm(v, &format!("{p}.1"));
    linear(v, &format!("{p}.3"), HIDDEN, HIDDEN);
}

fn block(v: &mut Vec<(String, Vec<usize>)>, p: &str) {
    for w in ["q", "k", "v", "o"] {
        linear(v, &format!("{p}.attn.{w}"), HIDDEN, HIDDEN);
    }
    norm(v, &format!("{p}.norm1"));
    linear(v, &format!("{p}.ffn.0"), HIDDEN, 2 * HIDDEN);
    linear(v, &format!("{p}.ffn.2"), 2 * HIDDEN, HIDDEN);
    norm(v, &format!("{p}.norm2"));
}

/// Every tensor of the network with its shape, in the order of `MODEL.md`.
pub fn architecture() -> Vec<(String, Vec<usize>)> {
    let mut v = Vec::new();
    // Backbone.
    mlp(&mut v, "bb.node_emb", 2 + 2 + AGENT_ATTR);
    v.push(("bb.pos_emb".into(), vec![HISTORY, HIDDEN]));
    block(&mut v, "bb.temporal");
    mlp(&mut v, "bb.aa_edge", 6);
    linear(&mut v, "bb.aa_nbr", HIDDEN, HIDDEN);
    block(&mut v, "bb.aa");
    mlp(&mut v, "bb.la_edge", 2 + 2 + LANE_ATTR);
    block(&mut v, "bb.la");
    block(&mut v, "bb.global");
    linear(&mut v, "bb.modes", HIDDEN, MODES * HIDDEN);
    norm(&mut v, "bb.modes_norm");
    // Decoder.
    mlp(&mut v, "dec.int_edge", 6);
    block(&mut v, "dec.int");
    for who in ["sv", "ego"] {
        mlp(&mut v, &format!("dec.{who}_obs_edge"), 6);
        block(&mut v, &format!("dec.{who}_obs"));
    }
    mlp(&mut v, "dec.ego_route_edge", 2 + 2 + ROUTE_ATTR);
    block(&mut v, "dec.ego_route");
    for who in ["ego", "sv"] {
        mlp(&mut v, &format!("dec.{who}_fuse"), 2 * HIDDEN + 2);
        norm(&mut v, &format!("dec.{who}_fuse_norm"));
        linear(&mut v, &format!("dec.{who}_head.0"), HIDDEN, HIDDEN);
        linear(&mut v, &format!("dec.{who}_head.2"), HIDDEN, 4 * CHUNK);
        linear(&mut v, &format!("dec.{who}_conf.0"), HIDDEN, HIDDEN);
        linear(&mut v, &format!("dec.{who}_conf.2"), HIDDEN, 1);
    }
    v
}

fn dtype_name(d: Dtype) -> String {
    format!("{d:?}")
}

impl Weights {
    /// Load `dir/model.json` and `dir/model.safetensors` and check both.
    pub fn load(dir: &Path) -> Result<Self, LoadError> {
        let json_path = dir.join("model.json");
        let text = std::fs::read_to_string(&json_path).map_err(|source| LoadError::Io {
            path: json_path.clone(),
            source,
        })?;
        let config: ModelConfig = serde_json::from_str(&text).map_err(|e| LoadError::Json {
            path: json_path.clone(),
            detail: e.to_string(),
        })?;
        config.check()?;

        let st_path = dir.join("model.safetensors");
        let bytes = std::fs::read(&st_path).map_err(|source| LoadError::Io {
            path: st_path.clone(),
            source,
        })?;
        let st =
            safetensors::SafeTensors::deserialize(&bytes).map_err(|e| LoadError::Safetensors {
                path: st_path.clone(),
                detail: e.to_string(),
            })?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.iter() {
            if view.dtype() != Dtype::F32 {
                return Err(LoadError::Dtype {
                    name: name.into(),
                    found: dtype_name(view.dtype()),
                });
            }
            // Read element-wise: the data of a safetensors file carries no alignment guarantee.
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.insert(
                name.to_string(),
                Tensor {
                    shape: view.shape().to_vec(),
                    data,
                },
            );
        }
        let w = Self { config, tensors };
        w.check()?;
        Ok(w)
    }

    /// Every tensor against the architecture: present, known, right shape, finite; and the
    /// configuration against caps.
    pub fn check(&self) -> Result<(), LoadError> {
        self.config.check()?;
        let arch = architecture();
        for (name, shape) in &arch {
            let t = self
                .tensors
                .get(name)
                .ok_or_else(|| LoadError::MissingTensor { name: name.clone() })?;
            if &t.shape != shape || t.data.len() != shape.iter().product::<usize>() {
                return Err(LoadError::Shape {
                    name: name.clone(),
                    found: t.shape.clone(),
                    expected: shape.clone(),
                });
            }
            if t.data.iter().any(|x| !x.is_finite()) {
                return Err(LoadError::NonFinite { name: name.clone() });
            }
        }
        if let Some(name) = self
            .tensors
            .keys()
            .find(|n| !arch.iter().any(|(a, _)| a == *n))
        {
            return Err(LoadError::UnexpectedTensor { name: name.clone() });
        }
        Ok(())
    }

    /// The data of tensor `name` (checked weights hold every architecture tensor).
    pub fn get(&self, name: &str) -> Result<&[f32], LoadError> {
        self.tensors
            .get(name)
            .map(|t| t.data.as_slice())
            .ok_or_else(|| LoadError::MissingTensor { name: name.into() })
    }

    /// Random weights with PyTorch's default scales (`Linear`: U(±1/√in)); LayerNorm affines
    /// are randomised too (near 1 and 0) so that a wrong affine cannot hide. For tests and
    /// benchmarks: the FLOPs do not depend on the values.
    pub fn random(seed: u64) -> Self {
        let mut rng = SplitMix(seed);
        let mut tensors = BTreeMap::new();
        for (name, shape) in architecture() {
            let n: usize = shape.iter().product();
            let is_norm = name.contains("norm") || name.contains(".1.");
            let data: Vec<f32> = if name == "bb.pos_emb" {
                (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect()
            } else if is_norm && name.ends_with("weight") {
                (0..n).map(|_| rng.uniform(0.8, 1.2)).collect()
            } else if is_norm {
                (0..n).map(|_| rng.uniform(-0.1, 0.1)).collect()
            } else {
                // Linear weight [out, in] or bias [out]: the fan-in is the last dim of the weight.
                let fan_in = if name.ends_with("weight") {
                    shape[1]
                } else {
                    linear_fan_in(&name)
                };
                let b = 1.0 / (fan_in as f32).sqrt();
                (0..n).map(|_| rng.uniform(-b, b)).collect()
            };
            tensors.insert(name, Tensor { shape, data });
        }
        let mut config = ModelConfig::expected();
        config.train = serde_json::json!({ "source": "random", "seed": seed });
        Self { config, tensors }
    }

    /// Write `dir/model.safetensors` and `dir/model.json` (the export format of `MODEL.md`).
    /// Writes whatever the tensors and configuration hold, checked or not (tests write bad
    /// models on purpose).
    pub fn save(&self, dir: &Path) -> Result<(), LoadError> {
        std::fs::create_dir_all(dir).map_err(|source| LoadError::Io {
            path: dir.into(),
            source,
        })?;
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(n, t)| {
                (
                    n.clone(),
                    t.shape.clone(),
                    t.data.iter().flat_map(|x| x.to_le_bytes()).collect(),
                )
            })
            .collect();
        let st_path = dir.join("model.safetensors");
        let mut views = Vec::with_capacity(bytes.len());
        for (n, s, b) in &bytes {
            let v =
                TensorView::new(Dtype::F32, s.clone(), b).map_err(|e| LoadError::Safetensors {
                    path: st_path.clone(),
                    detail: format!("`{n}`: {e}"),
                })?;
            views.push((n.clone(), v));
        }
        safetensors::serialize_to_file(views, None, &st_path).map_err(|e| {
            LoadError::Safetensors {
                path: st_path.clone(),
                detail: e.to_string(),
            }
        })?;
        let json_path = dir.join("model.json");
        let text = serde_json::to_string_pretty(&self.config).map_err(|e| LoadError::Json {
            path: json_path.clone(),
            detail: e.to_string(),
        })?;
        std::fs::write(&json_path, text).map_err(|source| LoadError::Io {
            path: json_path,
            source,
        })
    }
}

/// Fan-in of the `Linear` a bias belongs to (its weight's last dimension).
fn linear_fan_in(bias_name: &str) -> usize {
    let w = bias_name.trim_end_matches("bias").to_string() + "weight";
    architecture()
        .into_iter()
        .find(|(n, _)| *n == w)
        .map_or(HIDDEN, |(_, s)| s[1])
}

pub use vigil_interfaces::testing::SplitMix;

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("vigil_weights_{tag}_{}", std::process::id()))
    }

    #[test]
    fn architecture_names_are_unique_and_counted() {
        let a = architecture();
        let names: std::collections::BTreeSet<_> = a.iter().map(|(n, _)| n.clone()).collect();
        assert_eq!(names.len(), a.len());
        // 8 Blocks (4 backbone, 4 decoder).
        let blocks = a
            .iter()
            .filter(|(n, _)| n.ends_with("attn.q.weight"))
            .count();
        assert_eq!(blocks, 8);
        assert!(names.contains("dec.sv_head.2.weight"));
        assert_eq!(
            a.iter()
                .find(|(n, _)| n == "dec.ego_fuse.0.weight")
                .unwrap()
                .1,
            vec![64, 130]
        );
        assert_eq!(
            a.iter().find(|(n, _)| n == "bb.modes.weight").unwrap().1,
            vec![384, 64]
        );
    }

    #[test]
    fn round_trip() {
        let dir = tmp("rt");
        let w = Weights::random(3);
        w.save(&dir).unwrap();
        let r = Weights::load(&dir).unwrap();
        assert_eq!(r.tensors, w.tensors);
        assert_eq!(r.config.train["seed"], 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn truncated_file_and_garbage_json_are_errors() {
        let dir = tmp("trunc");
        Weights::random(1).save(&dir).unwrap();
        let p = dir.join("model.safetensors");
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = Weights::load(&dir).unwrap_err();
        assert!(matches!(e, LoadError::Safetensors { .. }), "{e}");
        std::fs::write(&p, b"xy").unwrap();
        assert!(matches!(
            Weights::load(&dir).unwrap_err(),
            LoadError::Safetensors { .. }
        ));
        std::fs::write(dir.join("model.json"), b"{\"version\": 1, \"hidden\": ").unwrap();
        let e = Weights::load(&dir).unwrap_err();
        assert!(
            matches!(e, LoadError::Json { .. }) && e.to_string().contains("model.json"),
            "{e}"
        );
        std::fs::write(dir.join("model.json"), b"{\"version\": 1}").unwrap();
        let e = Weights::load(&dir).unwrap_err().to_string();
        assert!(e.contains("missing field"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        let e = Weights::load(&dir).unwrap_err();
        assert!(matches!(e, LoadError::Io { .. }), "{e}");
    }

    #[test]
    fn wrong_dtype_is_named() {
        let dir = tmp("dtype");
        let w = Weights::random(1);
        w.save(&dir).unwrap();
        let mut views_data: Vec<(String, Vec<usize>, Vec<u8>, Dtype)> = w
            .tensors
            .iter()
            .map(|(n, t)| {
                (
                    n.clone(),
                    t.shape.clone(),
                    t.data.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    Dtype::F32,
                )
            })
            .collect();
        let bad = views_data
            .iter_mut()
            .find(|v| v.0 == "bb.aa.norm1.bias")
            .unwrap();
        bad.2 = vec![0u8; 64 * 2];
        bad.3 = Dtype::F16;
        let views: Vec<_> = views_data
            .iter()
            .map(|(n, s, b, d)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        safetensors::serialize_to_file(views, None, &dir.join("model.safetensors")).unwrap();
        let e = Weights::load(&dir).unwrap_err();
        assert!(
            matches!(&e, LoadError::Dtype { name, .. } if name == "bb.aa.norm1.bias"),
            "{e}"
        );
        assert!(e.to_string().contains("F16"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn non_finite_is_named() {
        let mut w = Weights::random(1);
        w.tensors.get_mut("dec.int.attn.q.bias").unwrap().data[3] = f32::NAN;
        let e = w.check().unwrap_err();
        assert!(
            matches!(&e, LoadError::NonFinite { name } if name == "dec.int.attn.q.bias"),
            "{e}"
        );
    }
}
