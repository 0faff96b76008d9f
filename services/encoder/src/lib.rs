//! The encoder process: validates scenes and runs the backbone into shared memory.
