//! Oriented rectangles and their overlap (separating-axis test).

use glam::Vec2;

/// An oriented box: a vehicle's footprint at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    pub center: Vec2,
    pub yaw: f32,
    pub half_length: f32,
    pub half_width: f32,
}

impl Footprint {
    /// A footprint of `length` × `width` centred at `center` with heading `yaw`.
    pub fn new(center: Vec2, yaw: f32, length: f32, width: f32) -> Self {
        Self {
            center,
            yaw,
            half_length: 0.5 * length,
            half_width: 0.5 * width,
        }
    }

    /// The same box grown by `margin` on every side.
    pub fn inflated(mut self, margin: f32) -> Self {
        self.half_length += margin;
        self.half_width += margin;
        self
    }

    /// Unit axes: forward and left.
    #[inline]
    pub fn axes(&self) -> (Vec2, Vec2) {
        let (s, c) = self.yaw.sin_cos();
        (Vec2::new(c, s), Vec2::new(-s, c))
    }

    /// The four corners, counter-clockwise from front-left.
    pub fn corners(&self) -> [Vec2; 4] {
        let (f, l) = self.axes();
        let a = f * self.half_length;
        let b = l * self.half_width;
        [
            self.center + a + b,
            self.center - a + b,
            self.center - a - b,
            self.center + a - b,
        ]
    }

    /// Radius of the circle that contains the box (for cheap rejection).
    #[inline]
    pub fn radius(&self) -> f32 {
        (self.half_length * self.half_length + self.half_width * self.half_width).sqrt()
    }

    /// Whether two boxes overlap (touching counts).
    pub fn overlaps(&self, other: &Footprint) -> bool {
        let d = other.center - self.center;
        let r = self.radius() + other.radius();
        if d.length_squared() > r * r {
            return false;
        }
        let (fa, la) = self.axes();
        let (fb, lb) = other.axes();
        for axis in [fa, la, fb, lb] {
            let pa = self.half_length * fa.dot(axis).abs() + self.half_width * la.dot(axis).abs();
            let pb = other.half_length * fb.dot(axis).abs() + other.half_width * lb.dot(axis).abs();
            if d.dot(axis).abs() > pa + pb {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_cases() {
        let a = Footprint::new(Vec2::ZERO, 0.0, 4.0, 2.0);
        assert!(a.overlaps(&Footprint::new(Vec2::new(3.9, 0.0), 0.0, 4.0, 2.0)));
        assert!(!a.overlaps(&Footprint::new(Vec2::new(4.1, 0.0), 0.0, 4.0, 2.0)));
        assert!(!a.overlaps(&Footprint::new(Vec2::new(0.0, 2.1), 0.0, 4.0, 2.0)));
        // Rotated 45°: its corner reaches 1.41 m + its centre offset.
        let r = Footprint::new(Vec2::new(3.3, 0.0), core::f32::consts::FRAC_PI_4, 2.0, 2.0);
        assert!(r.overlaps(&a));
        let r = Footprint::new(Vec2::new(3.5, 0.0), core::f32::consts::FRAC_PI_4, 2.0, 2.0);
        assert!(!r.overlaps(&a));
        // Diagonal gap that only the box axes (not the circles) separate.
        let b = Footprint::new(Vec2::new(3.0, 2.5), 0.0, 2.0, 2.0);
        assert!(!a.overlaps(&b));
    }

    #[test]
    fn corners_ccw() {
        let a = Footprint::new(Vec2::new(1.0, 1.0), 0.0, 4.0, 2.0);
        assert_eq!(a.corners()[0], Vec2::new(3.0, 2.0));
        assert_eq!(a.corners()[2], Vec2::new(-1.0, 0.0));
    }
}
