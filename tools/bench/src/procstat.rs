//! CPU time and memory of the stack's processes, from `/proc`.

use serde::Serialize;

/// One process's resource use.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ProcStat {
    pub pid: u32,
    pub name: String,
    /// User + system CPU time, seconds.
    pub cpu_s: f64,
    /// Resident set size now, KiB.
    pub rss_kib: u64,
    /// Peak resident set size, KiB.
    pub peak_rss_kib: u64,
}

fn clock_ticks() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as f64 } else { 100.0 }
}

/// Stats of `pid`, if it exists.
pub fn stat(pid: u32) -> Option<ProcStat> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may contain spaces: split after the last ')'.
    let close = s.rfind(')')?;
    let name = s[s.find('(')? + 1..close].to_string();
    let f: Vec<&str> = s[close + 2..].split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kib = |key: &str| {
        status
            .lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    Some(ProcStat {
        pid,
        name,
        cpu_s: (utime + stime) / clock_ticks(),
        rss_kib: kib("VmRSS:"),
        peak_rss_kib: kib("VmHWM:"),
    })
}

/// Direct children of `pid`.
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Ok(c) = std::fs::read_to_string(t.path().join("children")) {
                out.extend(c.split_whitespace().filter_map(|x| x.parse::<u32>().ok()));
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

/// Worker subcommand of a vigil process (`encoder`, `planner`, …) from its command line.
pub fn role(pid: u32) -> String {
    let role = std::fs::read(format!("/proc/{pid}/cmdline"))
        .ok()
        .and_then(|b| {
            b.split(|&c| c == 0)
                .nth(1)
                .map(|s| String::from_utf8_lossy(s).to_string())
        })
        .unwrap_or_else(|| "?".into());
    // A warm standby runs the same subcommand as its worker: named apart, or the RSS growth
    // (paired by name) would compare a spare with its worker. A spare promoted during the run
    // keeps the name it started with.
    let spare = std::fs::read(format!("/proc/{pid}/environ")).is_ok_and(|env| {
        env.split(|&c| c == 0)
            .any(|kv| kv == format!("{}=1", vigil_worker::promotion::STANDBY_ENV).as_bytes())
    });
    if spare {
        format!("{role} (standby)")
    } else {
        role
    }
}

/// The supervisor and its children.
pub fn stack(supervisor: u32) -> Vec<ProcStat> {
    let mut out = Vec::new();
    for pid in std::iter::once(supervisor).chain(children(supervisor)) {
        if let Some(mut s) = stat(pid) {
            s.name = role(pid);
            out.push(s);
        }
    }
    out
}
