//! Run reports. (Filled in with the run loop.)
