//! A deterministic parallel map over a few worker threads: results come back in input order
//! whatever the scheduling, so a run with `--jobs 2` is byte-identical to one with `--jobs 1`.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// `f(i)` for `i in 0..n` on `jobs` threads; `init` makes one per-thread state.
pub fn map<S, R: Send>(
    n: usize,
    jobs: usize,
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, usize) -> R + Sync,
) -> Vec<R> {
    map_fold(n, jobs, init, f, |_| ()).0
}

/// Like [`map`], also returning `fin` of every thread's final state (in no particular order).
/// The state never leaves its thread, so it need not be `Send`.
pub fn map_fold<S, R: Send, T: Send>(
    n: usize,
    jobs: usize,
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, usize) -> R + Sync,
    fin: impl Fn(S) -> T + Sync,
) -> (Vec<R>, Vec<T>) {
    let jobs = jobs.clamp(1, n.max(1));
    if jobs == 1 {
        let mut s = init();
        let r = (0..n).map(|i| f(&mut s, i)).collect();
        return (r, vec![fin(s)]);
    }
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..n).map(|_| None).collect());
    let states: Mutex<Vec<T>> = Mutex::new(vec![]);
    std::thread::scope(|sc| {
        for _ in 0..jobs {
            sc.spawn(|| {
                let mut s = init();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    let r = f(&mut s, i);
                    out.lock().unwrap()[i] = Some(r);
                }
                let t = fin(s);
                states.lock().unwrap().push(t);
            });
        }
    });
    let r = out
        .into_inner()
        .unwrap()
        .into_iter()
        .map(|r| r.unwrap())
        .collect();
    (r, states.into_inner().unwrap())
}

#[cfg(test)]
mod tests {
    #[test]
    fn order_is_kept() {
        let v = super::map(100, 3, || (), |_, i| i * 2);
        assert_eq!(v, (0..100).map(|i| i * 2).collect::<Vec<_>>());
    }
}
