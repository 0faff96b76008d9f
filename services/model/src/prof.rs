//! Optional phase timers (cargo feature `profile`): where a forward pass spends its time.
//!
//! `let _t = prof::span("name");` adds the time until the guard drops to the thread's total for
//! `name`. Without the feature the guard is empty and the calls compile to nothing, so the hot
//! path carries no timing code in a normal build.

#![forbid(unsafe_code)]

#[cfg(feature = "profile")]
mod imp {
    use std::cell::RefCell;
    use std::time::Instant;

    const MAX: usize = 32;

    thread_local! {
        static TOTALS: RefCell<([&'static str; MAX], [f64; MAX], usize)> = const { RefCell::new(([""; MAX], [0.0; MAX], 0)) };
    }

    /// Times a phase until dropped.
    pub struct Span(&'static str, Instant);

    impl Drop for Span {
        fn drop(&mut self) {
            let dt = self.1.elapsed().as_secs_f64();
            TOTALS.with(|t| {
                let mut t = t.borrow_mut();
                let n = t.2;
                if let Some(i) = t.0[..n].iter().position(|s| *s == self.0) {
                    t.1[i] += dt;
                } else if n < MAX {
                    t.0[n] = self.0;
                    t.1[n] = dt;
                    t.2 += 1;
                }
            });
        }
    }

    pub fn span(name: &'static str) -> Span {
        Span(name, Instant::now())
    }

    /// The totals (name, seconds) since the last reset.
    pub fn totals() -> Vec<(&'static str, f64)> {
        TOTALS.with(|t| {
            let t = t.borrow();
            (0..t.2).map(|i| (t.0[i], t.1[i])).collect()
        })
    }

    pub fn reset() {
        TOTALS.with(|t| t.borrow_mut().2 = 0);
    }
}

#[cfg(not(feature = "profile"))]
mod imp {
    /// Nothing (the `profile` feature is off).
    pub struct Span;

    impl Drop for Span {
        #[inline(always)]
        fn drop(&mut self) {}
    }

    #[inline(always)]
    pub fn span(_name: &'static str) -> Span {
        Span
    }

    pub fn totals() -> Vec<(&'static str, f64)> {
        Vec::new()
    }

    pub fn reset() {}
}

pub use imp::*;
