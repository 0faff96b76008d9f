//! Real-time placement (`realtime.enabled`, `vigil run --rt`): each process of the stack pins
//! itself to its role's core and, with `realtime.priority` > 0, asks for `SCHED_FIFO`.
//!
//! The layout keeps the two model passes a replan tick needs apart: the encoder, the monitor
//! and the supervisor on the first core the stack may use (they run one after the other on a
//! tick: scene → snapshot → verdict → decision), the planner on the last, so its MPP runs
//! beside the monitor's CMP instead of after it. A child inherits its parent's affinity, so
//! the supervisor passes the set it was started with in [`CORES_ENV`] before pinning itself.

use std::io;

use thiserror::Error;
use vigil_interfaces::WorkerKind;
use vigil_interfaces::config::RealtimeConfig;

/// Environment variable with the cores the stack may use (`0,1`), set by the supervisor for
/// its children.
pub const CORES_ENV: &str = "VIGIL_RT_CORES";

/// A failed placement.
#[derive(Debug, Error)]
pub enum RealtimeError {
    #[error("reading the cores this process may use: {0}")]
    Affinity(io::Error),
    #[error("{CORES_ENV}={value:?} is not a list of core numbers")]
    BadCores { value: String },
    #[error("pinning to core {core}: {source}")]
    Pin { core: usize, source: io::Error },
}

/// The cores this process may run on now (`sched_getaffinity`).
pub fn allowed_cores() -> Result<Vec<usize>, RealtimeError> {
    // SAFETY: `cpu_set_t` is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: a valid set of the size passed, for this process (pid 0).
    let r = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if r != 0 {
        return Err(RealtimeError::Affinity(io::Error::last_os_error()));
    }
    // SAFETY: reading bits of an initialised set, below CPU_SETSIZE.
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// The cores the stack may use: [`CORES_ENV`] when the supervisor set it, else this process's
/// own affinity.
pub fn stack_cores() -> Result<Vec<usize>, RealtimeError> {
    match std::env::var(CORES_ENV) {
        Ok(v) => {
            let cores: Result<Vec<usize>, _> = v.split(',').map(|c| c.trim().parse()).collect();
            match cores {
                Ok(c) if !c.is_empty() => Ok(c),
                _ => Err(RealtimeError::BadCores { value: v }),
            }
        }
        Err(_) => allowed_cores(),
    }
}

/// The core of `kind` among `cores` (any order): the planner on the highest, the rest on the
/// lowest.
pub fn core_for(kind: WorkerKind, cores: &[usize]) -> usize {
    let first = cores.iter().copied().min().unwrap_or(0);
    let last = cores.iter().copied().max().unwrap_or(0);
    match kind {
        WorkerKind::Planner => last,
        _ => first,
    }
}

/// Pin the calling thread (and what it spawns later) to `cores` (each below `CPU_SETSIZE`).
pub fn pin_to(cores: &[usize]) -> io::Result<()> {
    if cores.iter().any(|&c| c >= libc::CPU_SETSIZE as usize) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("core numbers {cores:?} beyond CPU_SETSIZE"),
        ));
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes within it (checked above).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cores {
            libc::CPU_SET(c, &mut set);
        }
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

fn policy(policy: i32, priority: i32) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a valid sched_param for the calling thread (pid 0).
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// `SCHED_FIFO` at `priority` for the calling thread (inherited by what it spawns later).
pub fn set_fifo(priority: u8) -> io::Result<()> {
    policy(libc::SCHED_FIFO, priority as i32)
}

/// The normal scheduler for the calling thread: a busy thread spawned by a `SCHED_FIFO` one
/// (a load generator) must not inherit a policy under which it never yields its core.
pub fn set_normal() -> io::Result<()> {
    policy(libc::SCHED_OTHER, 0)
}

/// The lowest priority of the normal scheduler (nice 19) for the calling thread and the threads
/// it spawns after: a helper beside the stack (the recorder) runs when the stack's processes
/// sleep and takes ~1.5 % of a core from a busy one, so it neither delays a tick nor starves
/// outright on a saturated machine (`SCHED_IDLE` would). Needs no privilege.
pub fn set_background() -> io::Result<()> {
    policy(libc::SCHED_OTHER, 0)?;
    // SAFETY: setpriority on the calling thread (who 0) has no memory effects.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 19) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Place this process as `kind` if `cfg.enabled`. A refused `SCHED_FIFO` is not an error
/// (logged; the placement holds); a refused pin is.
pub fn apply(cfg: &RealtimeConfig, kind: WorkerKind) -> Result<(), RealtimeError> {
    if !cfg.enabled {
        return Ok(());
    }
    let core = core_for(kind, &stack_cores()?);
    pin_to(&[core]).map_err(|source| RealtimeError::Pin { core, source })?;
    match (cfg.priority > 0).then(|| set_fifo(cfg.priority)) {
        Some(Err(e)) => tracing::warn!(
            process = kind.name(),
            core,
            "SCHED_FIFO {} refused ({e}): it needs root or CAP_SYS_NICE; pinned, normal scheduler",
            cfg.priority
        ),
        fifo => tracing::info!(
            process = kind.name(),
            core,
            fifo = fifo.is_some().then_some(cfg.priority),
            "real-time placement"
        ),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_planner_gets_a_core_of_its_own_when_there_are_two() {
        let cores = [0, 1];
        assert_eq!(core_for(WorkerKind::Planner, &cores), 1);
        for k in [
            WorkerKind::Encoder,
            WorkerKind::Monitor,
            WorkerKind::Supervisor,
        ] {
            assert_eq!(core_for(k, &cores), 0, "{k:?}");
        }
        // A stack confined to cores 2 and 5 stays on them; on one core everything shares it.
        assert_eq!(core_for(WorkerKind::Planner, &[5, 2]), 5);
        assert_eq!(core_for(WorkerKind::Monitor, &[5, 2]), 2);
        assert_eq!(core_for(WorkerKind::Planner, &[3]), 3);
    }
}
