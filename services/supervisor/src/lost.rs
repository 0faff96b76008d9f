//! Agents the scene lost. Perception may drop a track for a tick or more (an occlusion, a
//! classifier's flicker, a fault), but a car that was 10 m ahead does not vanish. The supervisor
//! remembers the last scene's agents; one seen within `fallback.lost_radius` of the ego that is
//! missing now — not gone beyond the scene's reach, not crowded out by its capacity — is held as
//! a ghost, moved at constant velocity from where it was last seen, for `fallback.lost_keep_ms`
//! or until it is seen again. The ghosts join the agents of the supervisor's own checks (the
//! watch and the pre-adoption check) and every tick holding one says `AGENT_LOST`; the network
//! never sees them.

use glam::Vec2;
use vigil_interfaces::*;

/// Ghosts held at once, at most (the nearest first when more are lost).
pub const MAX_GHOSTS: usize = 16;

/// The last scene's agents and the ghosts, all buffers allocated once.
pub struct Lost {
    radius: f32,
    keep_ns: i64,
    prev: Box<[Agent; MAX_AGENTS]>,
    prev_n: usize,
    prev_ns: i64,
    prev_ego: Vec2,
    ghosts: Box<[Agent; MAX_GHOSTS]>,
    /// When each ghost was last seen, and the time its state is at.
    seen_ns: [i64; MAX_GHOSTS],
    at_ns: [i64; MAX_GHOSTS],
    n: usize,
    /// This tick's scene with the ghosts appended, valid while [`Lost::held`].
    scene: Box<SceneInput>,
}

fn pos(a: &Agent) -> Vec2 {
    let s = a.history[HISTORY - 1];
    Vec2::new(s.x, s.y)
}

fn current(a: &Agent) -> bool {
    a.valid & (1 << (HISTORY - 1)) != 0
}

impl Lost {
    /// Agents within `radius` m of the ego that vanish are kept `keep_ms`; `radius` 0: off.
    pub fn new(radius: f64, keep_ms: u64) -> Self {
        Self {
            radius: radius as f32,
            keep_ns: keep_ms as i64 * 1_000_000,
            prev: Box::new(bytemuck::Zeroable::zeroed()),
            prev_n: 0,
            prev_ns: 0,
            prev_ego: Vec2::ZERO,
            ghosts: Box::new(bytemuck::Zeroable::zeroed()),
            seen_ns: [0; MAX_GHOSTS],
            at_ns: [0; MAX_GHOSTS],
            n: 0,
            scene: Box::new(bytemuck::Zeroable::zeroed()),
        }
    }

    /// A new episode: nothing seen before counts.
    pub fn reset(&mut self) {
        self.prev_n = 0;
        self.n = 0;
    }

    /// Whether a ghost is held this tick.
    pub fn held(&self) -> bool {
        self.n > 0
    }

    /// The ghosts held (their state moved to this tick's time).
    pub fn ghosts(&self) -> &[Agent] {
        &self.ghosts[..self.n]
    }

    /// This tick's scene with the ghosts appended (meaningful while [`Lost::held`]).
    pub fn scene(&self) -> &SceneInput {
        &self.scene
    }

    /// Compare this tick's valid `scene` (at `now_ns`) with the last one; returns whether a
    /// ghost is held.
    pub fn update(&mut self, scene: &SceneInput, now_ns: i64) -> bool {
        if self.radius <= 0.0 {
            return false;
        }
        let agents = scene.agents();
        let seen = |id: u32| agents.iter().any(|a| a.id == id && current(a));
        let e = scene.ego_now();
        let ego = Vec2::new(e.x, e.y);
        // Ghosts seen again or held long enough go.
        let mut k = 0;
        while k < self.n {
            if seen(self.ghosts[k].id) || now_ns - self.seen_ns[k] > self.keep_ns {
                self.n -= 1;
                self.ghosts.swap(k, self.n);
                self.seen_ns.swap(k, self.n);
                self.at_ns.swap(k, self.n);
            } else {
                k += 1;
            }
        }
        // A full scene keeps its nearest agents: one farther than its farthest was crowded out.
        let crowded_beyond = if agents.len() >= MAX_AGENTS {
            agents
                .iter()
                .map(|a| (pos(a) - ego).length())
                .fold(0.0f32, f32::max)
        } else {
            f32::INFINITY
        };
        for i in 0..self.prev_n {
            let a = self.prev[i];
            let d = (pos(&a) - self.prev_ego).length();
            if !current(&a)
                || d > self.radius
                || (pos(&a) - ego).length() >= crowded_beyond
                || seen(a.id)
                || self.ghosts[..self.n].iter().any(|g| g.id == a.id)
            {
                continue;
            }
            if self.n < MAX_GHOSTS {
                // Once per track lost, at debug: a scene that keeps losing tracks (the bench's
                // padded one loses 2–3 a tick) would otherwise log in most ticks; every answer
                // says it anyway (`AGENT_LOST`) and the report counts the ticks.
                tracing::debug!(
                    agent = a.id,
                    distance_m = d,
                    last_seen_ns = self.prev_ns,
                    "agent lost: held at constant velocity for the supervisor's checks"
                );
                self.ghosts[self.n] = a;
                self.seen_ns[self.n] = self.prev_ns;
                self.at_ns[self.n] = self.prev_ns;
                self.n += 1;
            }
        }
        self.prev_n = agents.len();
        self.prev[..self.prev_n].copy_from_slice(agents);
        self.prev_ns = now_ns;
        self.prev_ego = ego;
        if self.n == 0 {
            return false;
        }
        // The checks' scene: this one, and each ghost moved at its last velocity to now.
        *self.scene = *scene;
        let mut m = self.scene.num_agents as usize;
        for k in 0..self.n {
            let g = &mut self.ghosts[k];
            let dt = (now_ns - self.at_ns[k]) as f32 * 1e-9;
            let last = g.history[HISTORY - 1];
            for h in g.history.iter_mut() {
                h.x += last.vx * dt;
                h.y += last.vy * dt;
            }
            self.at_ns[k] = now_ns;
            if m < MAX_AGENTS {
                self.scene.agents[m] = *g;
                m += 1;
            }
        }
        self.scene.num_agents = m as u32;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_interfaces::testing::valid_scene;

    const T: i64 = 2_000_000_000;
    const TICK: i64 = 100_000_000;

    #[test]
    fn a_lead_that_vanishes_is_held_at_constant_velocity_until_seen_again_or_expired() {
        let mut s = valid_scene(T);
        s.num_agents = 1;
        let lead = s.agents[0];
        let v = lead.history[HISTORY - 1].vx;
        assert!(v > 1.0, "the fixture's lead moves");
        let mut l = Lost::new(40.0, 500);
        assert!(!l.update(&s, T));
        let mut gone = s.clone();
        gone.num_agents = 0;
        assert!(
            l.update(&gone, T + TICK),
            "a lead 20 m ahead vanished unseen"
        );
        assert_eq!(l.scene().agents().len(), 1);
        let g = l.scene().agents()[0];
        assert_eq!(g.id, lead.id);
        let moved = g.history[HISTORY - 1].x - lead.history[HISTORY - 1].x;
        assert!(
            (moved - v * 0.1).abs() < 1e-4,
            "moved {moved} in 0.1 s at {v} m/s"
        );
        // Still gone: moved on; seen again: released.
        assert!(l.update(&gone, T + 2 * TICK));
        let g2 = l.scene().agents()[0];
        assert!((g2.history[HISTORY - 1].x - g.history[HISTORY - 1].x - v * 0.1).abs() < 1e-4);
        assert!(!l.update(&s, T + 3 * TICK));
        // Gone for longer than it is kept: released after 500 ms.
        assert!(l.update(&gone, T + 4 * TICK));
        let mut t = T + 4 * TICK;
        let mut ticks = 0;
        while l.update(&gone, t + TICK) {
            t += TICK;
            ticks += 1;
            assert!(ticks < 10, "never released");
        }
        assert_eq!(ticks, 4, "held 0.5 s after it was last seen");
    }

    #[test]
    fn agents_far_away_or_crowded_out_are_not_lost() {
        let mut s = valid_scene(T);
        s.num_agents = 1;
        s.agents[0].history[HISTORY - 1].x = 60.0;
        let mut l = Lost::new(40.0, 1500);
        l.update(&s, T);
        let mut gone = s.clone();
        gone.num_agents = 0;
        assert!(!l.update(&gone, T + TICK), "60 m away is beyond the radius");
        // A full scene whose farthest agent is nearer than the vanished one crowded it out.
        let near = valid_scene(T);
        let mut full = near.clone();
        full.num_agents = MAX_AGENTS as u32;
        for (i, a) in full.agents.iter_mut().enumerate() {
            *a = near.agents[0];
            a.id = 1000 + i as u32;
            a.history[HISTORY - 1].x = 5.0;
        }
        let mut prev = full.clone();
        prev.agents[MAX_AGENTS - 1].id = 7;
        prev.agents[MAX_AGENTS - 1].history[HISTORY - 1].x = 30.0;
        let mut l = Lost::new(40.0, 1500);
        l.update(&prev, T);
        assert!(!l.update(&full, T + TICK), "crowded out, not lost");
        // Off: nothing is ever lost.
        let mut l = Lost::new(0.0, 1500);
        l.update(&s, T);
        assert!(!l.update(&gone, T + TICK));
    }
}
