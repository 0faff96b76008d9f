//! # vigil-fuzz
//!
//! Property-based fuzzing (proptest) of the parsers that take outside input: `SceneInput`
//! validation, the TOML config, the safetensors weights loader, the CommonRoad XML reader. Each
//! target (in `tests/fuzz.rs`) mutates real, valid inputs with shrinkable edits and asserts that
//! nothing panics or hangs — errors are fine.
//!
//! Budget: a normal test run does a small, fixed number of cases per target (deterministic
//! seed; `PROPTEST_CASES=N` changes it). `VIGIL_FUZZ_SECONDS=S` runs each target for S seconds
//! instead, in batches with fresh seeds (`VIGIL_FUZZ_SEED` picks the first), and prints the
//! cases executed; `VIGIL_FUZZ_ONLY=name` runs one target. A case running longer than
//! `VIGIL_FUZZ_HANG_SECONDS` (default 20) is a hang: the input is printed and the process
//! aborts. A panic is shrunk by proptest to a minimal input, which the failure prints; keep it
//! under `regressions/<target>/` (see `tests/fuzz.rs`).

#![forbid(unsafe_code)]

use std::cell::Cell;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestError, TestRng, TestRunner};

/// What a fuzz run did.
#[derive(Debug, Clone)]
pub struct Summary {
    pub name: String,
    /// Test-case executions (including shrinking, which only happens after a finding).
    pub executions: u64,
    /// Executions whose input the parser accepted (so what consumes it ran too).
    pub accepted: u64,
    pub batches: u32,
    pub seconds: f64,
}

thread_local! {
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

/// Panics of a fuzzing thread are expected while proptest shrinks; keep them off stderr (the
/// minimal one is reported by the failure).
fn install_quiet_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                default(info);
            }
        }));
    });
}

fn env_f64(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// Whether target `name` is selected by `VIGIL_FUZZ_ONLY` (all when unset).
pub fn selected(name: &str) -> bool {
    std::env::var("VIGIL_FUZZ_ONLY").map_or(true, |o| o.split(',').any(|x| x.trim() == name))
}

/// Run `test` on values of `strategy` within the budget (see the crate docs); `test` returns
/// whether the parser accepted the input. Panics with the minimal failing input when a case
/// panics.
pub fn fuzz<S>(
    name: &str,
    default_cases: u32,
    strategy: S,
    test: impl Fn(&S::Value) -> bool,
) -> Option<Summary>
where
    S: Strategy,
    S::Value: Debug,
{
    if !selected(name) {
        return None;
    }
    install_quiet_hook();
    let seconds = env_f64("VIGIL_FUZZ_SECONDS");
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_cases);
    let hang = Duration::from_secs_f64(env_f64("VIGIL_FUZZ_HANG_SECONDS").unwrap_or(20.0));
    let first_seed = std::env::var("VIGIL_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap_or(0);

    // Watchdog: the case being run and since when.
    let current: Arc<Mutex<Option<(Instant, String)>>> = Arc::new(Mutex::new(None));
    let done = Arc::new(AtomicBool::new(false));
    let dog = {
        let current = current.clone();
        let done = done.clone();
        let name = name.to_string();
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(200));
                let g = current.lock().unwrap_or_else(|e| e.into_inner());
                if let Some((t, desc)) = g.as_ref()
                    && t.elapsed() > hang
                {
                    eprintln!(
                        "vigil-fuzz {name}: HANG: a case has run for {:?} (limit {hang:?}); input:\n{desc}",
                        t.elapsed()
                    );
                    std::process::abort();
                }
            }
        })
    };

    let executions = AtomicU64::new(0);
    let accepted = AtomicU64::new(0);
    let t0 = Instant::now();
    let mut batches = 0u32;
    QUIET.with(|q| q.set(true));
    let result = loop {
        let seed = first_seed.wrapping_add(batches as u64);
        let mut seed_bytes = [0u8; 32];
        seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
        seed_bytes[8..16].copy_from_slice(&(name.len() as u64).to_le_bytes());
        for (i, b) in name.bytes().enumerate() {
            seed_bytes[16 + i % 16] ^= b;
        }
        let config = Config {
            cases: if seconds.is_some() { 256 } else { cases },
            failure_persistence: None,
            max_shrink_iters: 4096,
            max_shrink_time: 120_000,
            ..Config::default()
        };
        let mut runner = TestRunner::new_with_rng(
            config,
            TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes),
        );
        let r = runner.run(&strategy, |v| {
            {
                let mut desc = format!("{v:?}");
                desc.truncate(4000);
                *current.lock().unwrap_or_else(|e| e.into_inner()) = Some((Instant::now(), desc));
            }
            if test(&v) {
                accepted.fetch_add(1, Ordering::Relaxed);
            }
            *current.lock().unwrap_or_else(|e| e.into_inner()) = None;
            executions.fetch_add(1, Ordering::Relaxed);
            Ok(())
        });
        batches += 1;
        if r.is_err() {
            break r;
        }
        match seconds {
            Some(s) if t0.elapsed().as_secs_f64() < s => continue,
            _ => break r,
        }
    };
    QUIET.with(|q| q.set(false));
    done.store(true, Ordering::Relaxed);
    let _ = dog.join();
    let summary = Summary {
        name: name.to_string(),
        executions: executions.load(Ordering::Relaxed),
        accepted: accepted.load(Ordering::Relaxed),
        batches,
        seconds: t0.elapsed().as_secs_f64(),
    };
    match result {
        Ok(()) => {
            eprintln!(
                "vigil-fuzz {}: {} cases ({} accepted) in {} batches, {:.1} s, no finding",
                summary.name,
                summary.executions,
                summary.accepted,
                summary.batches,
                summary.seconds
            );
            Some(summary)
        }
        Err(TestError::Fail(reason, v)) => {
            panic!(
                "vigil-fuzz {name}: FINDING after {} executions ({:.1} s): {reason}\nminimal input: {v:?}",
                summary.executions, summary.seconds
            );
        }
        Err(TestError::Abort(reason)) => panic!("vigil-fuzz {name}: aborted: {reason}"),
    }
}

/// An edit of a byte string. Positions are fractions of the length (`p / 2^32`), so an edit
/// means the same on any input and shrinks towards the start.
#[derive(Debug, Clone)]
pub enum Edit {
    /// Overwrite one byte.
    Byte(u32, u8),
    /// Replace the digit at or after the position by another digit (the text stays well formed).
    Digit(u32, u8),
    /// Insert bytes.
    Insert(u32, Vec<u8>),
    /// Delete `n` bytes.
    Delete(u32, u16),
    /// Copy `n` bytes from the first position to the second.
    Duplicate(u32, u16, u32),
    /// Cut the input at the position.
    Truncate(u32),
}

fn at(p: u32, len: usize) -> usize {
    ((p as u64 * len as u64) >> 32) as usize
}

/// Apply `edits` to `base`.
pub fn apply(base: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = base.to_vec();
    for e in edits {
        let len = b.len();
        match e {
            Edit::Byte(p, v) if len > 0 => {
                let i = at(*p, len);
                b[i] = *v;
            }
            Edit::Digit(p, d) => {
                let i = at(*p, len);
                if let Some(j) = (i..len)
                    .chain(0..i)
                    .take(4096)
                    .find(|&j| b[j].is_ascii_digit())
                {
                    b[j] = b'0' + d % 10;
                }
            }
            Edit::Insert(p, v) => {
                let i = at(*p, len + 1).min(len);
                b.splice(i..i, v.iter().copied());
            }
            Edit::Delete(p, n) if len > 0 => {
                let i = at(*p, len);
                b.drain(i..(i + *n as usize).min(len));
            }
            Edit::Duplicate(p, n, q) if len > 0 => {
                let i = at(*p, len);
                let piece = b[i..(i + *n as usize).min(len)].to_vec();
                let j = at(*q, len + 1).min(len);
                b.splice(j..j, piece);
            }
            Edit::Truncate(p) => b.truncate(at(*p, len + 1)),
            _ => {}
        }
    }
    b
}

/// Edits of a text format: byte and digit changes, insertions of `tokens` (markup and numbers
/// a parser must handle) or random bytes, deletions, duplications, truncation.
pub fn text_edits(tokens: &'static [&'static str], max: usize) -> impl Strategy<Value = Vec<Edit>> {
    let token = prop::sample::select(tokens).prop_map(|t| t.as_bytes().to_vec());
    let edit = prop_oneof![
        3 => (any::<u32>(), any::<u8>()).prop_map(|(p, v)| Edit::Byte(p, v)),
        6 => (any::<u32>(), 0u8..10).prop_map(|(p, d)| Edit::Digit(p, d)),
        4 => (any::<u32>(), token).prop_map(|(p, t)| Edit::Insert(p, t)),
        1 => (any::<u32>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(p, v)| Edit::Insert(p, v)),
        2 => (any::<u32>(), 1u16..300).prop_map(|(p, n)| Edit::Delete(p, n)),
        1 => (any::<u32>(), 1u16..300, any::<u32>()).prop_map(|(p, n, q)| Edit::Duplicate(p, n, q)),
        1 => any::<u32>().prop_map(Edit::Truncate),
    ];
    prop::collection::vec(edit, 1..=max)
}

/// Edits of a binary format whose interesting part is `[0, head)` (a header): most edits land
/// there, some anywhere; values favour the boundaries of integer and float encodings.
pub fn binary_edits(len: usize, head: usize, max: usize) -> impl Strategy<Value = Vec<Edit>> {
    let frac = move |n: usize| ((n as u64) << 32) / len.max(1) as u64;
    let head_end = frac(head).min(u32::MAX as u64) as u32;
    let in_head = 0..=head_end.max(1);
    let special = prop::sample::select(
        &[
            0x00u8, 0x01, 0x7f, 0x80, 0xff, b'"', b'{', b'}', b'[', b']', b',', b':', b'0', b'9',
            b'-', b'e',
        ][..],
    );
    let edit = prop_oneof![
        6 => (in_head.clone(), special.clone()).prop_map(|(p, v)| Edit::Byte(p, v)),
        3 => (in_head.clone(), any::<u8>()).prop_map(|(p, v)| Edit::Byte(p, v)),
        4 => (in_head.clone(), 0u8..10).prop_map(|(p, d)| Edit::Digit(p, d)),
        2 => (any::<u32>(), any::<u8>()).prop_map(|(p, v)| Edit::Byte(p, v)),
        1 => (in_head.clone(), prop::collection::vec(any::<u8>(), 1..12)).prop_map(|(p, v)| Edit::Insert(p, v)),
        1 => (in_head.clone(), 1u16..64).prop_map(|(p, n)| Edit::Delete(p, n)),
        1 => any::<u32>().prop_map(Edit::Truncate),
    ];
    prop::collection::vec(edit, 1..=max)
}

/// 32-bit values at the edges of what a float or count field can hold.
pub const SPECIAL_F32: &[f32] = &[
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.0,
    -0.0,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    1.0e-45,
    -1.0e-45,
    1.0e6,
    1.000001e6,
    -1.0e7,
    core::f32::consts::PI,
    // Just beyond ±π (headings are checked against π plus a rounding hair).
    core::f32::consts::PI + 1.0e-4,
    -core::f32::consts::PI - 1.0e-4,
    100.0,
    100.001,
    40.0,
    40.001,
    6.0,
    6.001,
    -1.0,
    1.0e30,
];

/// 32-bit integers at the edges of counts, ids and enumerations.
pub const SPECIAL_U32: &[u32] = &[
    0,
    1,
    2,
    3,
    7,
    16,
    31,
    32,
    33,
    63,
    64,
    65,
    255,
    256,
    1023,
    1024,
    1025,
    0x7fff_ffff,
    0x8000_0000,
    u32::MAX,
];

/// 64-bit times at the edges.
pub const SPECIAL_I64: &[i64] = &[
    0,
    1,
    -1,
    i64::MIN,
    i64::MAX,
    i64::MIN + 1,
    i64::MAX - 1,
    100_000_000,
    -100_000_000,
    i64::MAX / 2,
    i64::MIN / 2,
    1 << 62,
    -(1 << 62),
];

/// A word-level edit of a `#[repr(C)]` message seen as bytes.
#[derive(Debug, Clone)]
pub enum WordEdit {
    Byte(u32, u8),
    F32(u32, f32),
    U32(u32, u32),
    I64(u32, i64),
    /// Fill the whole message from a seed (every field garbage at once).
    Random(u64),
}

/// Word edits of a message of `len` bytes.
pub fn word_edits(max: usize) -> impl Strategy<Value = Vec<WordEdit>> {
    let edit = prop_oneof![
        2 => (any::<u32>(), any::<u8>()).prop_map(|(p, v)| WordEdit::Byte(p, v)),
        4 => (any::<u32>(), prop::sample::select(SPECIAL_F32)).prop_map(|(p, v)| WordEdit::F32(p, v)),
        2 => (any::<u32>(), any::<f32>()).prop_map(|(p, v)| WordEdit::F32(p, v)),
        3 => (any::<u32>(), prop::sample::select(SPECIAL_U32)).prop_map(|(p, v)| WordEdit::U32(p, v)),
        2 => (any::<u32>(), prop::sample::select(SPECIAL_I64)).prop_map(|(p, v)| WordEdit::I64(p, v)),
        1 => (any::<u32>(), any::<i64>()).prop_map(|(p, v)| WordEdit::I64(p, v)),
        1 => any::<u64>().prop_map(WordEdit::Random),
    ];
    prop::collection::vec(edit, 1..=max)
}

/// Apply word edits to `bytes` in place; positions within `[lo, hi)` (a field region).
pub fn apply_words(bytes: &mut [u8], lo: usize, hi: usize, edits: &[WordEdit]) {
    let span = hi.saturating_sub(lo).max(1);
    let len = bytes.len();
    let pos = move |p: u32, align: usize| {
        let i = lo + at(p, span);
        (i / align * align).min(len.saturating_sub(align))
    };
    for e in edits {
        match *e {
            WordEdit::Byte(p, v) => {
                let i = pos(p, 1);
                bytes[i] = v;
            }
            WordEdit::F32(p, v) => {
                let i = pos(p, 4);
                bytes[i..i + 4].copy_from_slice(&v.to_ne_bytes());
            }
            WordEdit::U32(p, v) => {
                let i = pos(p, 4);
                bytes[i..i + 4].copy_from_slice(&v.to_ne_bytes());
            }
            WordEdit::I64(p, v) => {
                let i = pos(p, 8);
                bytes[i..i + 8].copy_from_slice(&v.to_ne_bytes());
            }
            WordEdit::Random(seed) => {
                let mut s = seed | 1;
                for b in bytes.iter_mut() {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    *b = s as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_apply_within_bounds() {
        let base = b"abc123def";
        assert_eq!(apply(base, &[Edit::Byte(0, b'x')]), b"xbc123def");
        assert_eq!(apply(base, &[Edit::Digit(0, 9)]), b"abc923def");
        assert_eq!(apply(base, &[Edit::Truncate(u32::MAX)]).len(), 9);
        assert_eq!(apply(base, &[Edit::Truncate(0)]).len(), 0);
        assert_eq!(
            apply(
                b"",
                &[Edit::Byte(5, 1), Edit::Delete(3, 4), Edit::Digit(0, 1)]
            ),
            b""
        );
        assert_eq!(
            apply(base, &[Edit::Insert(0, b"<".to_vec())]),
            b"<abc123def"
        );
        let mut m = [0u8; 16];
        apply_words(
            &mut m,
            0,
            16,
            &[WordEdit::I64(u32::MAX, -1), WordEdit::F32(u32::MAX, 1.0)],
        );
        assert_eq!(&m[8..12], &[0xff; 4]);
        assert_eq!(&m[12..16], &1.0f32.to_ne_bytes());
    }
}
