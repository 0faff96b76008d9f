//! The supervisor's IPC loop. (Filled in next.)
