//! Reading the decoder's output in the scene frame: what planner and monitor check.

#![forbid(unsafe_code)]

use vigil_interfaces::{HISTORY, HORIZON, MODES, ModelInput, TRAJ_POINTS};

use crate::Decoded;

/// The mode with the highest confidence of agent slot `i` (ties: the lower index).
pub fn most_confident(d: &Decoded, i: usize) -> usize {
    let mut best = 0;
    for k in 1..MODES {
        if d.confidence[i][k] > d.confidence[i][best] {
            best = k;
        }
    }
    best
}

/// Path of agent slot `i` in mode `k` in the scene frame, `out[0]` its current position and
/// `out[t]` the position `t` steps ahead: `R_i·loc + p_i + origin`.
pub fn to_scene(
    input: &ModelInput,
    d: &Decoded,
    i: usize,
    k: usize,
    out: &mut [[f32; 2]; TRAJ_POINTS],
) {
    let p = input.agent_xy[i][HISTORY - 1];
    let (s, c) = input.agent_yaw[i].sin_cos();
    let ox = p[0] + input.origin[0];
    let oy = p[1] + input.origin[1];
    out[0] = [ox, oy];
    for t in 0..HORIZON {
        let [lx, ly] = d.loc[i][k][t];
        out[t + 1] = [c * lx - s * ly + ox, s * lx + c * ly + oy];
    }
}

/// A scene-frame path of the ego (`xy[1..]` = steps 1..=HORIZON) in the ego's frame σ_0, as the
/// CMP decoder wants its fixed rollout.
pub fn to_ego_frame(
    input: &ModelInput,
    xy: &[[f32; 2]; TRAJ_POINTS],
    out: &mut [[f32; 2]; HORIZON],
) {
    let p = input.agent_xy[0][HISTORY - 1];
    let (s, c) = input.agent_yaw[0].sin_cos();
    for t in 0..HORIZON {
        let dx = xy[t + 1][0] - input.origin[0] - p[0];
        let dy = xy[t + 1][1] - input.origin[1] - p[1];
        out[t] = [c * dx + s * dy, -s * dx + c * dy];
    }
}
