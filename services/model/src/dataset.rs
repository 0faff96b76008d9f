//! Training samples on disk: safetensors shards of `ModelInput` plus futures.
//!
//! One tensor per `ModelInput` field, named after the field, with a leading sample dimension
//! (`agent_xy` is `[B, 33, 21, 2]` f32, `aa_index` `[B, 33, 8]` i32, …), plus `fut_xy`
//! `[B, 33, 80, 2]` f32 (positions relative to `origin`, like the history), `fut_valid`
//! `[B, 33, 80]` f32 and the provenance `meta` `[B, 4]` u32 (scenario seed, scenario type index,
//! tick, source: 0 the expert's log, 1 a perturbed fork, 2 a state visited by a planner under
//! test and relabelled by the expert). The field table below is the single source of the format: the writer, the
//! reader, the Python loader (`tools/train/vigil_train/data.py` reads the same names) and
//! `model.json` agree through it.

// Unsafe only where allowed explicitly (`simd_kernel!` expansions, documented).
#![deny(unsafe_code)]

use std::path::{Path, PathBuf};

use bytemuck::{Pod, Zeroable};
use safetensors::tensor::{Dtype, TensorView};
use thiserror::Error;
use vigil_interfaces::*;

/// Ground truth for one sample: the future of every model slot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Zeroable, Pod)]
pub struct Target {
    /// Future positions relative to `ModelInput::origin`, steps 1..=HORIZON after now.
    pub fut_xy: [[[f32; 2]; HORIZON]; MODEL_AGENTS],
    /// 1.0 where the agent exists at that step.
    pub fut_valid: [[f32; HORIZON]; MODEL_AGENTS],
}

/// Where a sample came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Meta {
    pub seed: u32,
    pub scenario_type: u32,
    pub tick: u32,
    /// Where the sample's state comes from: [`Meta::EXPERT`], [`Meta::PERTURBED`],
    /// [`Meta::DAGGER`].
    pub source: u32,
}

impl Meta {
    /// A window of the expert's own log.
    pub const EXPERT: u32 = 0;
    /// The expert's recovery from a perturbed state.
    pub const PERTURBED: u32 = 1;
    /// The expert's drive from a state a planner under test visited (DAgger).
    pub const DAGGER: u32 = 2;
}

/// One field of the on-disk format.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    pub name: &'static str,
    pub dtype: Dtype,
    /// Shape of one sample.
    pub shape: &'static [usize],
    offset: usize,
    bytes: usize,
}

macro_rules! fields {
    ($ty:ty; $($name:ident : $dtype:ident [$($dim:expr),*]),+ $(,)?) => {
        &[$(Field {
            name: stringify!($name),
            dtype: Dtype::$dtype,
            shape: &[$($dim),*],
            offset: core::mem::offset_of!($ty, $name),
            bytes: core::mem::size_of::<$ty>() * 0 + { let n: usize = 1 $(* $dim)*; n * 4 },
        }),+]
    };
}

/// The `ModelInput` tensors, in file order.
pub const INPUT_FIELDS: &[Field] = fields!(ModelInput;
    origin: F32[2],
    num_agents: U32[],
    num_lanes: U32[],
    num_route: U32[],
    num_obstacles: U32[],
    agent_index: I32[MODEL_AGENTS],
    agent_id: U32[MODEL_AGENTS],
    agent_xy: F32[MODEL_AGENTS, HISTORY, 2],
    agent_valid: F32[MODEL_AGENTS, HISTORY],
    agent_yaw: F32[MODEL_AGENTS],
    agent_attr: F32[MODEL_AGENTS, AGENT_ATTR],
    agent_mask: F32[MODEL_AGENTS],
    aa_index: I32[MODEL_AGENTS, K_AA],
    la_index: I32[MODEL_AGENTS, K_LA],
    obs_index: I32[MODEL_AGENTS, K_OBS],
    lane_xy: F32[MODEL_LANES, 2],
    lane_dir: F32[MODEL_LANES, 2],
    lane_attr: F32[MODEL_LANES, LANE_ATTR],
    lane_mask: F32[MODEL_LANES],
    route_xy: F32[MODEL_ROUTE, 2],
    route_dir: F32[MODEL_ROUTE, 2],
    route_attr: F32[MODEL_ROUTE, ROUTE_ATTR],
    route_mask: F32[MODEL_ROUTE],
    obs_xy: F32[MODEL_OBSTACLES, 2],
    obs_yaw: F32[MODEL_OBSTACLES],
    obs_size: F32[MODEL_OBSTACLES, 2],
    obs_mask: F32[MODEL_OBSTACLES],
);

/// The `Target` tensors.
pub const TARGET_FIELDS: &[Field] = fields!(Target;
    fut_xy: F32[MODEL_AGENTS, HORIZON, 2],
    fut_valid: F32[MODEL_AGENTS, HORIZON],
);

const _: () = {
    // The field table covers every byte of both structs, so no field can be forgotten.
    let mut n = 0;
    let mut i = 0;
    while i < INPUT_FIELDS.len() {
        n += INPUT_FIELDS[i].bytes;
        i += 1;
    }
    assert!(n == core::mem::size_of::<ModelInput>());
    let mut n = 0;
    let mut i = 0;
    while i < TARGET_FIELDS.len() {
        n += TARGET_FIELDS[i].bytes;
        i += 1;
    }
    assert!(n == core::mem::size_of::<Target>());
};

/// Errors reading or writing shards; each names the file and, where it applies, the tensor.
#[derive(Debug, Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a safetensors file: {detail}")]
    Format { path: PathBuf, detail: String },
    #[error("{path}: tensor `{tensor}` {detail}")]
    Tensor {
        path: PathBuf,
        tensor: String,
        detail: String,
    },
}

/// A sample in memory.
#[derive(Debug, Clone)]
pub struct Sample {
    pub input: Box<ModelInput>,
    pub target: Box<Target>,
    pub meta: Meta,
}

/// Writes samples into shards of `shard_size` samples: `DIR/shard_00000.safetensors`, …
pub struct ShardWriter {
    dir: PathBuf,
    shard_size: usize,
    features: Option<crate::features::Rules>,
    pending: Vec<Sample>,
    shards: usize,
    written: usize,
}

impl ShardWriter {
    /// A writer into `dir` (created if missing).
    pub fn new(dir: &Path, shard_size: usize) -> Result<Self, DatasetError> {
        std::fs::create_dir_all(dir).map_err(|source| DatasetError::Io {
            path: dir.into(),
            source,
        })?;
        Ok(Self {
            dir: dir.into(),
            shard_size: shard_size.max(1),
            features: None,
            pending: Vec::new(),
            shards: 0,
            written: 0,
        })
    }

    /// Record in every shard (safetensors metadata `features`) the rules its inputs were built
    /// with, so a trainer can refuse mixed sets and write the rules into the model's
    /// `model.json`: a checkpoint must be served with the rules it was trained on.
    pub fn with_features(mut self, rules: crate::features::Rules) -> Self {
        self.features = Some(rules);
        self
    }

    /// Queue a sample; writes a shard when `shard_size` are queued.
    pub fn push(
        &mut self,
        input: &ModelInput,
        target: &Target,
        meta: Meta,
    ) -> Result<(), DatasetError> {
        self.pending.push(Sample {
            input: Box::new(*input),
            target: Box::new(*target),
            meta,
        });
        if self.pending.len() >= self.shard_size {
            self.flush()?;
        }
        Ok(())
    }

    /// Write the queued samples as a shard.
    pub fn flush(&mut self) -> Result<(), DatasetError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let path = self
            .dir
            .join(format!("shard_{:05}.safetensors", self.shards));
        write_shard(&path, &self.pending, self.features)?;
        self.written += self.pending.len();
        self.shards += 1;
        self.pending.clear();
        Ok(())
    }

    /// Flush and report `(samples, shards)` written.
    pub fn finish(mut self) -> Result<(usize, usize), DatasetError> {
        self.flush()?;
        Ok((self.written, self.shards))
    }
}

fn gather(samples: &[Sample], field: &Field, bytes_of: impl Fn(&Sample) -> &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(samples.len() * field.bytes);
    for s in samples {
        out.extend_from_slice(&bytes_of(s)[field.offset..field.offset + field.bytes]);
    }
    out
}

/// Write `samples` to one shard file, with the feature rules they were built with (metadata
/// `features`) when known.
pub fn write_shard(
    path: &Path,
    samples: &[Sample],
    features: Option<crate::features::Rules>,
) -> Result<(), DatasetError> {
    let b = samples.len();
    let mut buffers: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for f in INPUT_FIELDS {
        buffers.push((
            f.name.into(),
            f.dtype,
            shape(b, f.shape),
            gather(samples, f, |s| bytemuck::bytes_of(&*s.input)),
        ));
    }
    for f in TARGET_FIELDS {
        buffers.push((
            f.name.into(),
            f.dtype,
            shape(b, f.shape),
            gather(samples, f, |s| bytemuck::bytes_of(&*s.target)),
        ));
    }
    let meta: Vec<u32> = samples
        .iter()
        .flat_map(|s| {
            [
                s.meta.seed,
                s.meta.scenario_type,
                s.meta.tick,
                s.meta.source,
            ]
        })
        .collect();
    buffers.push((
        "meta".into(),
        Dtype::U32,
        vec![b, 4],
        bytemuck::cast_slice(&meta).to_vec(),
    ));
    let views: Vec<(String, TensorView<'_>)> = buffers
        .iter()
        .map(|(n, d, s, data)| {
            (
                n.clone(),
                TensorView::new(*d, s.clone(), data).expect("shape matches data"),
            )
        })
        .collect();
    let tmp = path.with_extension("tmp");
    let metadata = features
        .map(|r| std::collections::HashMap::from([("features".to_string(), r.name().to_string())]));
    safetensors::serialize_to_file(views, metadata, &tmp).map_err(|e| DatasetError::Format {
        path: tmp.clone(),
        detail: e.to_string(),
    })?;
    std::fs::rename(&tmp, path).map_err(|source| DatasetError::Io {
        path: path.into(),
        source,
    })
}

fn shape(b: usize, s: &[usize]) -> Vec<usize> {
    let mut v = vec![b];
    v.extend_from_slice(s);
    v
}

/// Read every sample of a shard, checking each tensor's dtype and shape.
pub fn read_shard(path: &Path) -> Result<Vec<Sample>, DatasetError> {
    let data = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.into(),
        source,
    })?;
    let st = safetensors::SafeTensors::deserialize(&data).map_err(|e| DatasetError::Format {
        path: path.into(),
        detail: e.to_string(),
    })?;
    let tensor_err = |tensor: &str, detail: String| DatasetError::Tensor {
        path: path.into(),
        tensor: tensor.into(),
        detail,
    };
    let meta = st
        .tensor("meta")
        .map_err(|e| tensor_err("meta", e.to_string()))?;
    let b = *meta
        .shape()
        .first()
        .ok_or_else(|| tensor_err("meta", "has no sample dimension".into()))?;
    let mut samples: Vec<Sample> = (0..b)
        .map(|_| Sample {
            input: boxed_zeroed(),
            target: boxed_zeroed(),
            meta: Meta::default(),
        })
        .collect();
    let fill = |f: &Field, dst: &mut dyn FnMut(usize) -> *mut u8| -> Result<(), DatasetError> {
        let t = st
            .tensor(f.name)
            .map_err(|e| tensor_err(f.name, e.to_string()))?;
        if t.dtype() != f.dtype {
            return Err(tensor_err(
                f.name,
                format!("has dtype {:?}, expected {:?}", t.dtype(), f.dtype),
            ));
        }
        let want = shape(b, f.shape);
        if t.shape() != want.as_slice() {
            return Err(tensor_err(
                f.name,
                format!("has shape {:?}, expected {:?}", t.shape(), want),
            ));
        }
        for i in 0..b {
            let src = &t.data()[i * f.bytes..(i + 1) * f.bytes];
            // SAFETY: `dst(i)` points at `f.bytes` bytes of field `f` inside a Pod struct.
            #[allow(unsafe_code)]
            unsafe {
                core::ptr::copy_nonoverlapping(src.as_ptr(), dst(i).add(f.offset), f.bytes)
            };
        }
        Ok(())
    };
    for f in INPUT_FIELDS {
        let ptrs: Vec<*mut u8> = samples
            .iter_mut()
            .map(|s| bytemuck::bytes_of_mut(&mut *s.input).as_mut_ptr())
            .collect();
        fill(f, &mut |i| ptrs[i])?;
    }
    for f in TARGET_FIELDS {
        let ptrs: Vec<*mut u8> = samples
            .iter_mut()
            .map(|s| bytemuck::bytes_of_mut(&mut *s.target).as_mut_ptr())
            .collect();
        fill(f, &mut |i| ptrs[i])?;
    }
    let m: &[u32] =
        bytemuck::try_cast_slice(meta.data()).map_err(|e| tensor_err("meta", format!("{e:?}")))?;
    if meta.shape() != [b, 4] {
        return Err(tensor_err(
            "meta",
            format!("has shape {:?}, expected [{b}, 4]", meta.shape()),
        ));
    }
    for (i, s) in samples.iter_mut().enumerate() {
        s.meta = Meta {
            seed: m[i * 4],
            scenario_type: m[i * 4 + 1],
            tick: m[i * 4 + 2],
            source: m[i * 4 + 3],
        };
    }
    Ok(samples)
}

/// Read only the `ModelInput` tensors of a safetensors file with a leading sample dimension:
/// a shard, or a parity fixture that stores its inputs under the same names (`MODEL.md`).
pub fn read_inputs(path: &Path) -> Result<Vec<Box<ModelInput>>, DatasetError> {
    let data = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.into(),
        source,
    })?;
    let st = safetensors::SafeTensors::deserialize(&data).map_err(|e| DatasetError::Format {
        path: path.into(),
        detail: e.to_string(),
    })?;
    let tensor_err = |tensor: &str, detail: String| DatasetError::Tensor {
        path: path.into(),
        tensor: tensor.into(),
        detail,
    };
    let origin = st
        .tensor("origin")
        .map_err(|e| tensor_err("origin", e.to_string()))?;
    let b = *origin
        .shape()
        .first()
        .ok_or_else(|| tensor_err("origin", "has no sample dimension".into()))?;
    let mut inputs: Vec<Box<ModelInput>> = (0..b).map(|_| boxed_zeroed()).collect();
    for f in INPUT_FIELDS {
        let t = st
            .tensor(f.name)
            .map_err(|e| tensor_err(f.name, e.to_string()))?;
        if t.dtype() != f.dtype {
            return Err(tensor_err(
                f.name,
                format!("has dtype {:?}, expected {:?}", t.dtype(), f.dtype),
            ));
        }
        let want = shape(b, f.shape);
        if t.shape() != want.as_slice() {
            return Err(tensor_err(
                f.name,
                format!("has shape {:?}, expected {:?}", t.shape(), want),
            ));
        }
        for (i, input) in inputs.iter_mut().enumerate() {
            let src = &t.data()[i * f.bytes..(i + 1) * f.bytes];
            bytemuck::bytes_of_mut(&mut **input)[f.offset..f.offset + f.bytes].copy_from_slice(src);
        }
    }
    Ok(inputs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::valid_scene;

    #[test]
    fn shard_round_trip_is_exact() {
        let dir = std::env::temp_dir().join(format!("vigil_ds_{}", std::process::id()));
        let mut w = ShardWriter::new(&dir, 2)
            .unwrap()
            .with_features(crate::features::Rules::V1);
        let mut inputs = Vec::new();
        for k in 0..3 {
            let input = crate::features::build(
                &valid_scene(2_000_000_000 + k * DT_NS),
                crate::features::Rules::V1,
            );
            let mut target: Box<Target> = boxed_zeroed();
            target.fut_xy[1][5] = [k as f32, 2.0];
            target.fut_valid[1][5] = 1.0;
            w.push(
                &input,
                &target,
                Meta {
                    seed: 7,
                    scenario_type: 3,
                    tick: k as u32,
                    source: Meta::PERTURBED,
                },
            )
            .unwrap();
            inputs.push((input, target));
        }
        assert_eq!(w.finish().unwrap(), (3, 2));
        // Every shard records its feature rules (the trainer reads them).
        for k in 0..2 {
            let data = std::fs::read(dir.join(format!("shard_0000{k}.safetensors"))).unwrap();
            let (_, header) = safetensors::SafeTensors::read_metadata(&data).unwrap();
            let md = header.metadata().clone().unwrap_or_default();
            assert_eq!(md.get("features").map(String::as_str), Some("v1"));
        }
        let a = read_shard(&dir.join("shard_00000.safetensors")).unwrap();
        let b = read_shard(&dir.join("shard_00001.safetensors")).unwrap();
        let all: Vec<_> = a.into_iter().chain(b).collect();
        assert_eq!(all.len(), 3);
        for (k, (s, (input, target))) in all.iter().zip(&inputs).enumerate() {
            assert_eq!(bytemuck::bytes_of(&*s.input), bytemuck::bytes_of(&**input));
            assert_eq!(
                bytemuck::bytes_of(&*s.target),
                bytemuck::bytes_of(&**target)
            );
            assert_eq!(
                s.meta,
                Meta {
                    seed: 7,
                    scenario_type: 3,
                    tick: k as u32,
                    source: Meta::PERTURBED,
                }
            );
        }
        let only = read_inputs(&dir.join("shard_00000.safetensors")).unwrap();
        assert_eq!(only.len(), 2);
        assert_eq!(
            bytemuck::bytes_of(&*only[1]),
            bytemuck::bytes_of(&*inputs[1].0)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn wrong_shape_is_named() {
        let dir = std::env::temp_dir().join(format!("vigil_ds_bad_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.safetensors");
        let data = vec![0u8; 4 * 3];
        let meta = vec![0u8; 16];
        let views = vec![
            (
                "meta".to_string(),
                TensorView::new(Dtype::U32, vec![1, 4], &meta).unwrap(),
            ),
            (
                "origin".to_string(),
                TensorView::new(Dtype::F32, vec![1, 3], &data).unwrap(),
            ),
        ];
        safetensors::serialize_to_file(views, None, &path).unwrap();
        let e = read_shard(&path).unwrap_err().to_string();
        assert!(e.contains("`origin`") && e.contains("[1, 3]"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
