//! Shared helpers of the integration tests: parity fixtures and constructed scenes.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use vigil_interfaces::*;

/// `services/model/<rel>`.
pub fn crate_path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// `config/model/` of the workspace (the shipped checkpoint).
pub fn config_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/model")
}

/// A parity fixture: inputs and the PyTorch outputs (f32 tensors by name).
pub struct Fixture {
    pub inputs: Vec<Box<ModelInput>>,
    pub tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
}

impl Fixture {
    pub fn load(path: &Path) -> Fixture {
        let inputs = vigil_model::dataset::read_inputs(path).unwrap_or_else(|e| panic!("{e}"));
        let bytes = std::fs::read(path).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut tensors = HashMap::new();
        let optional = ["cmp6_loc", "cmp6_scale", "cmp6_logits"];
        for name in [
            "ego_rollout",
            "features",
            "mpp_loc",
            "mpp_scale",
            "mpp_logits",
            "cmp_loc",
            "cmp_scale",
            "cmp_logits",
        ]
        .into_iter()
        .chain(optional)
        {
            let t = match st.tensor(name) {
                Ok(t) => t,
                Err(_) if optional.contains(&name) => continue,
                Err(e) => panic!("{path:?}: {name}: {e}"),
            };
            assert_eq!(t.dtype(), safetensors::Dtype::F32, "{name}");
            let data = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.insert(name.to_string(), (t.shape().to_vec(), data));
        }
        Fixture { inputs, tensors }
    }

    /// Sample `f` of tensor `name`, flattened.
    pub fn sample(&self, name: &str, f: usize) -> &[f32] {
        let (shape, data) = &self.tensors[name];
        let per: usize = shape[1..].iter().product();
        &data[f * per..(f + 1) * per]
    }

    pub fn rollout(&self, f: usize) -> [[f32; 2]; HORIZON] {
        let s = self.sample("ego_rollout", f);
        let mut r = [[0.0; 2]; HORIZON];
        for t in 0..HORIZON {
            r[t] = [s[2 * t], s[2 * t + 1]];
        }
        r
    }
}

/// Max |a − b| over the valid agents' rows of a per-agent tensor (`per` floats per agent).
pub fn max_abs_valid(input: &ModelInput, ours: &[f32], theirs: &[f32], per: usize) -> f32 {
    assert_eq!(ours.len(), MODEL_AGENTS * per);
    assert_eq!(theirs.len(), MODEL_AGENTS * per);
    let mut worst = 0.0f32;
    for i in 0..MODEL_AGENTS {
        if input.agent_mask[i] == 0.0 {
            continue;
        }
        for j in i * per..(i + 1) * per {
            let d = (ours[j] - theirs[j]).abs();
            // NaN counts as infinitely wrong.
            worst = if d.is_nan() {
                f32::INFINITY
            } else {
                worst.max(d)
            };
        }
    }
    worst
}

/// The random-weight model of the parity fixtures.
pub fn random_model() -> vigil_model::Model {
    let dir = crate_path("tests/fixtures/random");
    vigil_model::Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

/// The fixture scenes (sample 0: full scene, 32 SVs; 1: intersection; 2: partial histories).
pub fn fixture_scenes() -> Vec<Box<ModelInput>> {
    vigil_model::dataset::read_inputs(&crate_path("tests/fixtures/random/parity.safetensors"))
        .unwrap()
}

/// Straight ahead at `v` m/s in the ego frame, steps 1..=HORIZON.
pub fn straight(v: f32) -> [[f32; 2]; HORIZON] {
    std::array::from_fn(|t| [(t + 1) as f32 * DT * v, 0.0])
}

/// The same random weights with the v2 settings (`tests/fixtures/random_v2`).
pub fn random_model_v2() -> vigil_model::Model {
    let dir = crate_path("tests/fixtures/random_v2");
    vigil_model::Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

/// The v3 random-weight model (`tests/fixtures/random_v3`: version 3, the same weights).
pub fn random_model_v3() -> vigil_model::Model {
    let dir = crate_path("tests/fixtures/random_v3");
    vigil_model::Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

/// The v3 fixture scenes (the v2 fixture's synthetic scenes).
pub fn fixture_scenes_v3() -> Vec<Box<ModelInput>> {
    vigil_model::dataset::read_inputs(&crate_path("tests/fixtures/random_v3/parity.safetensors"))
        .unwrap()
}

/// The v2 fixture scenes (featurised with the v2 ego-neighbour ranking; same kinds as
/// [`fixture_scenes`]).
pub fn fixture_scenes_v2() -> Vec<Box<ModelInput>> {
    vigil_model::dataset::read_inputs(&crate_path("tests/fixtures/random_v2/parity.safetensors"))
        .unwrap()
}
