//! systemd's service notifications (`sd_notify(3)`), spoken directly: one datagram per message
//! to the socket in `$NOTIFY_SOCKET` (a path, or an abstract name starting with `@`). Under a
//! unit with `Type=notify` the supervisor says `READY=1` once every worker runs, `WATCHDOG=1`
//! from its loop at half of `$WATCHDOG_USEC` (so a hung loop is restarted by systemd's
//! `WatchdogSec`), and `STOPPING=1` on the way out. Without `$NOTIFY_SOCKET` every call is a
//! no-op. Sending never blocks (a full socket drops the message) and is not retried: the
//! watchdog ping comes again within half its period.

use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

/// The variables this protocol reads; workers must not inherit them (only the main process
/// speaks for the unit).
pub const ENV: [&str; 3] = ["NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"];

/// The supervisor's line to systemd.
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
    /// Half of `$WATCHDOG_USEC`, when the unit has a watchdog for this process.
    ping: Option<Duration>,
    last_ping: Instant,
}

impl Notifier {
    /// From the environment; a socket that cannot be opened is warned about once and ignored.
    pub fn from_env() -> Self {
        let target = std::env::var("NOTIFY_SOCKET")
            .ok()
            .and_then(|s| match open(&s) {
                Ok(t) => Some(t),
                Err(e) => {
                    tracing::warn!(socket = s, "NOTIFY_SOCKET unusable, not notifying: {e}");
                    None
                }
            });
        let for_us = std::env::var("WATCHDOG_PID")
            .ok()
            .and_then(|p| p.parse::<u32>().ok())
            .is_none_or(|p| p == std::process::id());
        let ping = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|u| u.parse::<u64>().ok())
            .filter(|&u| u > 0 && for_us)
            .map(|u| Duration::from_micros(u / 2));
        Self {
            target,
            ping,
            last_ping: Instant::now(),
        }
    }

    /// Whether notifications go anywhere.
    pub fn enabled(&self) -> bool {
        self.target.is_some()
    }

    /// The watchdog ping interval, when the unit asked for one.
    pub fn ping_interval(&self) -> Option<Duration> {
        self.target.as_ref().and(self.ping)
    }

    fn send(&self, msg: &str) {
        if let Some((sock, addr)) = &self.target {
            let _ = sock.send_to_addr(msg.as_bytes(), addr);
        }
    }

    /// The stack runs: every worker spoke.
    pub fn ready(&self) {
        self.send("READY=1\nSTATUS=running");
    }

    /// A human-readable state for `systemctl status`.
    pub fn status(&self, status: &str) {
        if self.enabled() {
            self.send(&format!("STATUS={status}"));
        }
    }

    /// Called from the loop on every pass: pings the watchdog when half its period has passed.
    pub fn alive(&mut self) {
        if let Some(p) = self.ping_interval()
            && self.last_ping.elapsed() >= p
        {
            self.send("WATCHDOG=1");
            self.last_ping = Instant::now();
        }
    }

    /// Shutting down.
    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }
}

fn open(path: &str) -> std::io::Result<(UnixDatagram, SocketAddr)> {
    let addr = match path.strip_prefix('@') {
        Some(name) => {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(name.as_bytes())?
        }
        None => SocketAddr::from_pathname(path)?,
    };
    let sock = UnixDatagram::unbound()?;
    sock.set_nonblocking(true)?;
    Ok((sock, addr))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_reach_the_socket_and_the_watchdog_is_paced() {
        let dir = std::env::temp_dir().join(format!("vigil-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let rx = UnixDatagram::bind(&path).unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let (sock, addr) = open(path.to_str().unwrap()).unwrap();
        let mut n = Notifier {
            target: Some((sock, addr)),
            ping: Some(Duration::from_millis(20)),
            last_ping: Instant::now(),
        };
        n.ready();
        let mut buf = [0u8; 256];
        let k = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1\nSTATUS=running");
        // Called far more often than the period: one ping per period.
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(110) {
            n.alive();
        }
        rx.set_nonblocking(true).unwrap();
        let mut pings = 0;
        while let Ok(k) = rx.recv(&mut buf) {
            assert_eq!(&buf[..k], b"WATCHDOG=1");
            pings += 1;
        }
        assert!((3..=6).contains(&pings), "{pings} pings in 110 ms at 20 ms");
        // Without a socket nothing happens.
        let mut off = Notifier {
            target: None,
            ping: Some(Duration::ZERO),
            last_ping: Instant::now(),
        };
        off.alive();
        assert!(!off.enabled() && off.ping_interval().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
