//! Clocks. Scene time comes from the scene source (`i64` nanoseconds, the source's clock);
//! stage stamps are `CLOCK_MONOTONIC` nanoseconds, which every process on the host shares, so a
//! stamp written in one process can be subtracted from one written in another.

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; both clocks used here always exist on Linux.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Monotonic wall-clock time in nanoseconds, comparable across processes on one host.
#[inline]
pub fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time of the calling thread in nanoseconds: what a pass costs, whatever else the
/// machine runs (benchmarks).
#[inline]
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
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
