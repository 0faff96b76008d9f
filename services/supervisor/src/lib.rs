//! Scheduling, watchdog, fallback, stitching, child processes.
