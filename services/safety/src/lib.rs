//! Footprints, collision, time to collision, drivable area, trajectory validation.
