//! Per-tick states of road users, shared by the traffic model, the log, the world and metrics.

use vigil_interfaces::AgentKind;

use crate::geom::{Obb, V2, dir};

/// A road user at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentState {
    pub id: u32,
    pub kind: AgentKind,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// Speed along the heading, m/s.
    pub v: f64,
    pub length: f64,
    pub width: f64,
}

impl AgentState {
    pub fn pos(&self) -> V2 {
        V2::new(self.x, self.y)
    }
    pub fn vel(&self) -> V2 {
        dir(self.yaw) * self.v
    }
    pub fn bbox(&self) -> Obb {
        Obb::new(self.pos(), self.yaw, self.length, self.width)
    }
}

/// The ego at one tick: kinematic bicycle state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoState {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub v: f64,
    /// Longitudinal acceleration applied over the following step, m/s².
    pub a: f64,
    /// Front-wheel steering angle, rad.
    pub steer: f64,
}

impl EgoState {
    pub fn pos(&self) -> V2 {
        V2::new(self.x, self.y)
    }
}

/// The ego's dimensions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoShape {
    pub length: f64,
    pub width: f64,
    pub wheelbase: f64,
}

impl EgoShape {
    pub fn bbox(&self, s: &EgoState) -> Obb {
        Obb::new(s.pos(), s.yaw, self.length, self.width)
    }
}
