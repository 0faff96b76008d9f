//! Clocks. Scene time comes from the scene source (`i64` nanoseconds, the source's clock);
//! stage stamps are `CLOCK_MONOTONIC` nanoseconds, which every process on the host shares, so a
//! stamp written in one process can be subtracted from one written in another.

/// Monotonic wall-clock time in nanoseconds, comparable across processes on one host.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Seconds to nanoseconds, rounded to the nearest nanosecond.
#[inline]
pub fn secs_to_ns(s: f64) -> i64 {
    (s * 1e9).round() as i64
}

/// Nanoseconds to seconds.
#[inline]
pub fn ns_to_secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}
