//! Child processes. (Filled in with the run loop.)
