//! Every buffer a forward pass uses, allocated once.
//!
//! The planner and monitor run the decoder every tick under a deadline: an allocation there is
//! a page fault or a lock away from a missed tick. `Workspace::new` sizes everything for the
//! largest scene (33 agents × 6 modes × 8 neighbours), warms faer's per-thread GEMM buffer and
//! resolves the kernels' instruction set, so the forward calls on that thread allocate nothing (a test checks it with a counting
//! allocator).

#![forbid(unsafe_code)]

use crate::attention;
use crate::backbone;
use crate::decoder;
use crate::geometry::Agents;
use crate::model::Model;

/// Scratch memory of [`Model`]'s forward passes; one per thread that runs them, created on that
/// thread (the GEMM buffer it warms is the creating thread's; a workspace moved to another thread
/// still works, but that thread's first product allocates its buffer once).
#[derive(Debug)]
pub struct Workspace {
    pub(crate) att: attention::Scratch,
    pub(crate) bb: backbone::Scratch,
    pub(crate) dec: decoder::Scratch,
    pub(crate) agents: Agents,
}

impl Workspace {
    /// Buffers for `model` (the sizes depend only on the architecture).
    pub fn new(_model: &Model) -> Self {
        crate::linalg::warm_up();
        // Resolve the kernels' instruction set now (its first call reads the environment).
        crate::simd::level();
        let rows = decoder::MAX_ROWS.max(vigil_interfaces::MODEL_AGENTS);
        let keys = decoder::MAX_EDGES.max(backbone::MAX_KEY_ROWS);
        Self {
            att: attention::Scratch::new(rows, keys),
            bb: backbone::Scratch::default(),
            dec: decoder::Scratch::default(),
            agents: Agents::EMPTY,
        }
    }
}
