//! Agent frames σ_i and the agents a forward pass computes.
//!
//! The formulas are written exactly as `MODEL.md` (and the PyTorch reference) write them, in the
//! same operation order, so both sides round alike: Rᵀv = (c·vx + s·vy, −s·vx + c·vy),
//! Rv = (c·vx − s·vy, s·vx + c·vy).

#![forbid(unsafe_code)]

use glam::Vec2;
use vigil_interfaces::{HISTORY, MODEL_AGENTS, ModelInput};

/// `Rᵀ v`: scene → agent frame.
#[inline(always)]
pub fn rot_t(c: f32, s: f32, v: Vec2) -> Vec2 {
    Vec2::new(c * v.x + s * v.y, -s * v.x + c * v.y)
}

/// `R v`: agent frame → scene.
#[inline(always)]
pub fn rot(c: f32, s: f32, v: Vec2) -> Vec2 {
    Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// A row index of a neighbourhood array read defensively: `None` for −1 and for anything out of
/// range (a corrupt input must not index out of bounds).
#[inline(always)]
pub fn index(i: i32, len: usize) -> Option<usize> {
    (i >= 0 && (i as usize) < len).then_some(i as usize)
}

/// The agents a pass computes ("active"), compacted, with their frames.
///
/// Active = slot 0 (the ego), every slot with `agent_mask = 1`, and — transitively — every slot
/// an active agent's `aa_index` names (whose state an active agent reads). Other slots cannot
/// influence an active one, so skipping them leaves active outputs unchanged.
#[derive(Debug, Clone, Copy)]
pub struct Agents {
    /// Number of active agents.
    pub n: usize,
    /// Slot of active agent `a`, ascending (`slot[0] = 0`, the ego).
    pub slot: [usize; MODEL_AGENTS],
    /// Active index of each slot, −1 when not computed.
    pub pos: [i32; MODEL_AGENTS],
    /// Current position p_a (relative to `origin`), by active index.
    pub p: [Vec2; MODEL_AGENTS],
    /// cos α_a, sin α_a, α_a.
    pub c: [f32; MODEL_AGENTS],
    pub s: [f32; MODEL_AGENTS],
    pub yaw: [f32; MODEL_AGENTS],
    /// d_a = x^{H−1} − x^{H−2} when both valid, else 0 (scene orientation).
    pub d: [Vec2; MODEL_AGENTS],
}

impl Agents {
    /// No agent.
    pub const EMPTY: Agents = Agents {
        n: 0,
        slot: [0; MODEL_AGENTS],
        pos: [-1; MODEL_AGENTS],
        p: [Vec2::ZERO; MODEL_AGENTS],
        c: [0.0; MODEL_AGENTS],
        s: [0.0; MODEL_AGENTS],
        yaw: [0.0; MODEL_AGENTS],
        d: [Vec2::ZERO; MODEL_AGENTS],
    };

    /// The active agents of `input`.
    pub fn build(input: &ModelInput) -> Self {
        let mut want = [false; MODEL_AGENTS];
        want[0] = true;
        for (w, m) in want.iter_mut().zip(&input.agent_mask) {
            *w |= *m != 0.0;
        }
        // Closure over aa_index (at most MODEL_AGENTS rounds; in practice one).
        loop {
            let mut changed = false;
            for i in 0..MODEL_AGENTS {
                if want[i] {
                    for &j in &input.aa_index[i] {
                        if let Some(j) = index(j, MODEL_AGENTS).filter(|&j| !want[j]) {
                            want[j] = true;
                            changed = true;
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let mut a = Agents::EMPTY;
        for i in 0..MODEL_AGENTS {
            if !want[i] {
                continue;
            }
            let k = a.n;
            a.n += 1;
            a.slot[k] = i;
            a.pos[i] = k as i32;
            let xy = &input.agent_xy[i];
            a.p[k] = Vec2::from(xy[HISTORY - 1]);
            a.yaw[k] = input.agent_yaw[i];
            a.c[k] = a.yaw[k].cos();
            a.s[k] = a.yaw[k].sin();
            let v = &input.agent_valid[i];
            let both = v[HISTORY - 1] * v[HISTORY - 2];
            a.d[k] = (Vec2::from(xy[HISTORY - 1]) - Vec2::from(xy[HISTORY - 2])) * both;
        }
        a
    }

    /// The active agents of `input` reordered: the ego, then the active agents whose slot has
    /// `first[slot]` set, then the others (each group by ascending slot). Returns them and the
    /// count of the ego plus the first group.
    pub fn build_ordered(input: &ModelInput, first: &[bool; MODEL_AGENTS]) -> (Self, usize) {
        let all = Self::build(input);
        let mut a = Agents::EMPTY;
        for pass in 0..2 {
            for k in 0..all.n {
                let i = all.slot[k];
                let group = if i == 0 || first[i] { 0 } else { 1 };
                if group != pass {
                    continue;
                }
                let m = a.n;
                a.n += 1;
                a.slot[m] = i;
                a.pos[i] = m as i32;
                a.p[m] = all.p[k];
                a.c[m] = all.c[k];
                a.s[m] = all.s[k];
                a.yaw[m] = all.yaw[k];
                a.d[m] = all.d[k];
            }
            if pass == 0 {
                let n_first = a.n;
                if n_first == all.n {
                    return (a, n_first);
                }
            }
        }
        let n_first = (0..a.n)
            .take_while(|&m| a.slot[m] == 0 || first[a.slot[m]])
            .count();
        (a, n_first)
    }

    /// Active index of the agent in slot `j` of a neighbourhood array, if any.
    #[inline(always)]
    pub fn neighbour(&self, j: i32) -> Option<usize> {
        index(j, MODEL_AGENTS).and_then(|j| (self.pos[j] >= 0).then_some(self.pos[j] as usize))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::boxed_zeroed;

    #[test]
    fn rotations_invert() {
        let (c, s) = (0.3f32.cos(), 0.3f32.sin());
        let v = Vec2::new(1.5, -2.0);
        let w = rot_t(c, s, rot(c, s, v));
        assert!((w - v).length() < 1e-6);
        // R(90°)·x̂ = ŷ.
        let y = rot(0.0, 1.0, Vec2::X);
        assert_eq!(y, Vec2::Y);
        assert_eq!(rot_t(0.0, 1.0, Vec2::Y), Vec2::X);
    }

    #[test]
    fn active_agents_are_valid_ones_plus_referenced() {
        let mut m = boxed_zeroed::<ModelInput>();
        m.aa_index = [[-1; vigil_interfaces::K_AA]; MODEL_AGENTS];
        m.agent_mask[0] = 1.0;
        m.agent_mask[1] = 1.0;
        m.agent_mask[4] = 1.0;
        m.aa_index[4][0] = 7; // 7 is invalid but read by 4
        m.aa_index[7][0] = 9; // and 9 by 7
        m.aa_index[1][0] = 99; // out of range: ignored
        let a = Agents::build(&m);
        assert_eq!(a.n, 5);
        assert_eq!(&a.slot[..5], &[0, 1, 4, 7, 9]);
        assert_eq!(a.pos[7], 3);
        assert_eq!(a.pos[2], -1);
        assert_eq!(a.neighbour(9), Some(4));
        assert_eq!(a.neighbour(-1), None);
    }
}
