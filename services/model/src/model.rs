//! The public entry points: [`Model`] (load once), [`Workspace`] (one per thread), the backbone
//! and the two decoder modes, and their output [`Decoded`].

#![forbid(unsafe_code)]

use std::path::Path;

use bytemuck::{Pod, Zeroable};
use vigil_interfaces::*;

use crate::backbone::Backbone;
use crate::decoder::Decoder;
use crate::weights::{LoadError, ModelConfig, Weights};
pub use crate::workspace::Workspace;

/// Decoder output, in agent frames σ_i: per slot and mode, `HORIZON` steps of Laplace location
/// and scale, the mode logits and their softmax. Slots the pass did not compute are zero.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Zeroable, Pod)]
pub struct Decoded {
    pub loc: [[[[f32; 2]; HORIZON]; MODES]; MODEL_AGENTS],
    pub scale: [[[[f32; 2]; HORIZON]; MODES]; MODEL_AGENTS],
    pub logits: [[f32; MODES]; MODEL_AGENTS],
    pub confidence: [[f32; MODES]; MODEL_AGENTS],
}

impl Decoded {
    /// A zeroed output on the heap (it is 0.5 MB).
    pub fn boxed() -> Box<Self> {
        boxed_zeroed()
    }

    /// The most confident mode of slot `i` (ties: the lower index).
    pub fn best_mode(&self, i: usize) -> usize {
        crate::predict::most_confident(self, i)
    }

    /// Step `t` (0-based: step t + 1 after now) of slot `i`, mode `k`, in the scene frame:
    /// `R_i·loc + p_i + origin`.
    pub fn scene_point(&self, input: &ModelInput, i: usize, k: usize, t: usize) -> [f32; 2] {
        let p = input.agent_xy[i][HISTORY - 1];
        let (s, c) = input.agent_yaw[i].sin_cos();
        let [x, y] = self.loc[i][k][t];
        [
            c * x - s * y + p[0] + input.origin[0],
            s * x + c * y + p[1] + input.origin[1],
        ]
    }

    /// The whole path of slot `i`, mode `k`, in the scene frame (`HORIZON` steps).
    pub fn scene_path(
        &self,
        input: &ModelInput,
        i: usize,
        k: usize,
        out: &mut [[f32; 2]; HORIZON],
    ) {
        for (t, o) in out.iter_mut().enumerate() {
            *o = self.scene_point(input, i, k, t);
        }
    }

    fn clear_inactive(&mut self, active: &crate::geometry::Agents) {
        for i in 0..MODEL_AGENTS {
            if active.pos[i] < 0 {
                self.loc[i] = [[[0.0; 2]; HORIZON]; MODES];
                self.scale[i] = [[[0.0; 2]; HORIZON]; MODES];
                self.logits[i] = [0.0; MODES];
                self.confidence[i] = [0.0; MODES];
            }
        }
    }
}

/// The network, loaded and checked. Immutable and shareable across threads; each thread runs it
/// with its own [`Workspace`].
#[derive(Debug, Clone)]
pub struct Model {
    pub config: ModelConfig,
    pub backbone: Backbone,
    pub decoder: Decoder,
}

impl Model {
    /// Load `dir/model.safetensors` and `dir/model.json` (`config/model/` in a deployment).
    pub fn load(dir: &Path) -> Result<Self, LoadError> {
        Self::from_weights(&Weights::load(dir)?)
    }

    /// Build from checked weights (checks them again: `Weights` fields are public).
    pub fn from_weights(w: &Weights) -> Result<Self, LoadError> {
        w.check()?;
        Ok(Self {
            config: w.config.clone(),
            backbone: Backbone::load(w)?,
            decoder: Decoder::load(w)?,
        })
    }

    /// The featurisation rules this model was trained on: build its `ModelInput`s with
    /// `features::Scratch::new(model.features())`.
    pub fn features(&self) -> crate::features::Rules {
        self.config.features
    }

    /// The monitor's horizon in chunks whose SV confidence this model was trained for
    /// (`model.json` `monitor_chunks`, v3); `None` for v1/v2 models. Decode CMP with
    /// [`Model::decode_cmp_chunks`] to this many chunks and the logits are that confidence.
    pub fn monitor_chunks(&self) -> Option<usize> {
        (self.config.monitor_chunks > 0).then_some(self.config.monitor_chunks)
    }

    /// The chunks a monitor that checks `horizon_chunks` chunks must decode with
    /// [`Model::decode_cmp_chunks`] for predictions to its horizon *and* a confidence this
    /// model was trained to give there: its `monitor_chunks` (v3) or its SV horizon (v2, a
    /// confidence after the last decoded chunk) when those are within reach; a v1 model's
    /// confidence exists only after all its chunks, so it decodes them all.
    pub fn monitor_decode_chunks(&self, horizon_chunks: usize) -> usize {
        let h = horizon_chunks.clamp(1, CHUNKS);
        match self.monitor_chunks() {
            Some(m) => h.max(m),
            None if self.config.sv_chunks <= h => h,
            None => CHUNKS,
        }
    }

    /// The backbone: node and mode features of every valid agent, snapshot layout
    /// `[agent][1 + MODES][HIDDEN]`. Invalid slots are written as zeros.
    pub fn backbone(
        &self,
        input: &ModelInput,
        ws: &mut Workspace,
        features: &mut [f32; SNAPSHOT_FEATURES],
    ) {
        self.backbone.forward(input, ws, features);
    }

    /// MPP: ego and SVs decoded jointly, `MODES` joint futures (mode k of every agent together).
    pub fn decode_mpp(
        &self,
        input: &ModelInput,
        features: &[f32; SNAPSHOT_FEATURES],
        ws: &mut Workspace,
        out: &mut Decoded,
    ) {
        self.decoder.forward(input, features, None, CHUNKS, ws, out);
        out.clear_inactive(&ws.agents);
    }

    /// CMP: the ego's rollout fixed to `ego_rollout` (ego frame σ_0, index t = step t + 1), SVs
    /// decoded conditioned on it, causally (SV step 5c+1.. sees the ego up to step 5c). The ego's
    /// output is the rollout itself, scale 1, logits 0.
    pub fn decode_cmp(
        &self,
        input: &ModelInput,
        features: &[f32; SNAPSHOT_FEATURES],
        ego_rollout: &[[f32; 2]; HORIZON],
        ws: &mut Workspace,
        out: &mut Decoded,
    ) {
        self.decoder
            .forward(input, features, Some(ego_rollout), CHUNKS, ws, out);
        out.clear_inactive(&ws.agents);
    }

    /// CMP limited to the first `chunks` chunks (`5·chunks` steps; the monitor needs its
    /// horizon only): SVs are decoded for `min(sv_chunks, chunks)` chunks, so their outputs up
    /// to that step equal [`Model::decode_cmp`]'s bit for bit (CMP is causal); later steps
    /// follow the last decoded chunk's displacement (as after `sv_chunks`), and the logits come
    /// from the hidden state after the last decoded chunk. With `chunks ≥ sv_chunks` the output
    /// is `decode_cmp`'s.
    pub fn decode_cmp_chunks(
        &self,
        input: &ModelInput,
        features: &[f32; SNAPSHOT_FEATURES],
        ego_rollout: &[[f32; 2]; HORIZON],
        chunks: usize,
        ws: &mut Workspace,
        out: &mut Decoded,
    ) {
        self.decoder
            .forward(input, features, Some(ego_rollout), chunks.max(1), ws, out);
        out.clear_inactive(&ws.agents);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::{ModelConfig, Weights};

    fn model(config: ModelConfig) -> Model {
        let mut w = Weights::random(3);
        w.config = ModelConfig {
            train: w.config.train.clone(),
            ..config
        };
        Model::from_weights(&w).unwrap()
    }

    #[test]
    fn the_monitor_decodes_its_horizon_where_the_model_has_a_confidence_there() {
        // v1: confidence only after all 16 chunks.
        assert_eq!(
            model(ModelConfig::expected()).monitor_decode_chunks(6),
            CHUNKS
        );
        // v2 (SVs decoded for 6 chunks): the confidence after chunk 6 is its last.
        let v2 = model(ModelConfig::v2());
        assert_eq!(v2.monitor_decode_chunks(6), 6);
        assert_eq!(v2.monitor_decode_chunks(10), 10);
        assert_eq!(v2.monitor_decode_chunks(4), CHUNKS);
        // v3 (monitor confidence trained after chunk 6).
        let v3 = model(ModelConfig::v3());
        assert_eq!(v3.monitor_decode_chunks(6), 6);
        assert_eq!(v3.monitor_decode_chunks(2), 6);
        assert_eq!(v3.monitor_decode_chunks(9), 9);
        assert_eq!(v3.monitor_decode_chunks(0), 6);
        assert_eq!(v3.monitor_decode_chunks(99), CHUNKS);
    }
}
