//! The MPP planner process.
