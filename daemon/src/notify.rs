//! systemd's service notification protocol (`sd_notify(3)`): `READY=1`,
//! `WATCHDOG=1`, `STATUS=…` and `STOPPING=1`, each one datagram to the
//! Unix socket named by `$NOTIFY_SOCKET` (a path, or `@name` in the
//! abstract namespace). Without `$NOTIFY_SOCKET` every call is a no-op, so
//! `hde run` behaves the same on a terminal.
//!
//! Hand-written, not the `sd-notify` crate: std's `UnixDatagram` and
//! `SocketAddr::from_abstract_name` make the whole protocol one page, with
//! no dependency, and `WATCHDOG_PID` is honoured as `sd_watchdog_enabled(3)`
//! does ([decision 0003](../../docs/decisions/0003-service-notification.md)).

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

/// The variables systemd passes to the main process; the supervisor removes
/// them from its children's environment (only the main process notifies).
pub const ENV_VARS: [&str; 3] = ["NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"];

/// The notification environment is unusable.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// `$NOTIFY_SOCKET` is neither an absolute path nor `@abstract`.
    #[error("NOTIFY_SOCKET={0:?} is neither an absolute path nor an @abstract socket name")]
    BadSocket(String),
    /// `$WATCHDOG_USEC` is not a positive integer.
    #[error("WATCHDOG_USEC={0:?} is not a positive number of microseconds")]
    BadWatchdog(String),
    /// The socket could not be created or the datagram not sent.
    #[error("cannot notify the service manager at {socket:?}: {source}")]
    Send {
        /// `$NOTIFY_SOCKET`.
        socket: String,
        /// Why.
        source: std::io::Error,
    },
}

/// A connection to the service manager, or nothing when not run by one.
#[derive(Debug)]
pub struct Notifier {
    target: Option<Target>,
    watchdog: Option<Duration>,
}

#[derive(Debug)]
struct Target {
    socket: UnixDatagram,
    addr: SocketAddr,
    name: String,
}

impl Notifier {
    /// A notifier that never sends anything.
    pub fn disabled() -> Notifier {
        Notifier {
            target: None,
            watchdog: None,
        }
    }

    /// From this process's environment (`NOTIFY_SOCKET`, `WATCHDOG_USEC`,
    /// `WATCHDOG_PID`).
    pub fn from_env() -> Result<Notifier, NotifyError> {
        let socket = std::env::var_os("NOTIFY_SOCKET");
        let usec = std::env::var_os("WATCHDOG_USEC");
        let pid = std::env::var_os("WATCHDOG_PID");
        Notifier::from_vars(
            socket.as_deref(),
            usec.as_deref(),
            pid.as_deref(),
            std::process::id(),
        )
    }

    /// From explicit values of the three variables; `my_pid` is compared
    /// with `WATCHDOG_PID` (the watchdog is someone else's if they differ).
    pub fn from_vars(
        notify_socket: Option<&OsStr>,
        watchdog_usec: Option<&OsStr>,
        watchdog_pid: Option<&OsStr>,
        my_pid: u32,
    ) -> Result<Notifier, NotifyError> {
        let Some(raw) = notify_socket.filter(|s| !s.is_empty()) else {
            return Ok(Notifier::disabled());
        };
        let name = raw.to_string_lossy().into_owned();
        let bytes = raw.as_bytes();
        let addr = if let Some(abstract_name) = bytes.strip_prefix(b"@") {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(abstract_name)
        } else if bytes.starts_with(b"/") {
            SocketAddr::from_pathname(std::path::Path::new(raw))
        } else {
            return Err(NotifyError::BadSocket(name));
        }
        .map_err(|_| NotifyError::BadSocket(name.clone()))?;
        let socket = UnixDatagram::unbound().map_err(|source| NotifyError::Send {
            socket: name.clone(),
            source,
        })?;
        let mine = match watchdog_pid.map(|p| p.to_string_lossy().trim().to_owned()) {
            None => true,
            Some(p) if p.is_empty() => true,
            Some(p) => p.parse::<u32>().ok() == Some(my_pid),
        };
        let watchdog = match watchdog_usec.map(|u| u.to_string_lossy().trim().to_owned()) {
            Some(u) if mine => match u.parse::<u64>() {
                Ok(n) if n > 0 => Some(Duration::from_micros(n)),
                _ => return Err(NotifyError::BadWatchdog(u)),
            },
            _ => None,
        };
        Ok(Notifier {
            target: Some(Target { socket, addr, name }),
            watchdog,
        })
    }

    /// Whether a service manager listens.
    pub fn is_active(&self) -> bool {
        self.target.is_some()
    }

    /// The watchdog timeout (`WATCHDOG_USEC`) if this process must ping.
    pub fn watchdog_timeout(&self) -> Option<Duration> {
        self.watchdog
    }

    /// How often to ping: a quarter of the timeout (systemd asks for at
    /// least every half), so one late ping on a busy machine is harmless.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog.map(|t| t / 4)
    }

    /// Sends one notification of `KEY=value` lines as it is.
    pub fn send(&self, state: &str) -> Result<(), NotifyError> {
        let Some(t) = &self.target else {
            return Ok(());
        };
        t.socket
            .send_to_addr(state.as_bytes(), &t.addr)
            .map(|_| ())
            .map_err(|source| NotifyError::Send {
                socket: t.name.clone(),
                source,
            })
    }

    /// `READY=1` with a status line.
    pub fn ready(&self, status: &str) -> Result<(), NotifyError> {
        self.send(&format!("READY=1\nSTATUS={}", one_line(status)))
    }

    /// `WATCHDOG=1`: the pipeline is healthy.
    pub fn watchdog(&self) -> Result<(), NotifyError> {
        self.send("WATCHDOG=1")
    }

    /// `STATUS=…` (shown by `systemctl status`).
    pub fn status(&self, status: &str) -> Result<(), NotifyError> {
        self.send(&format!("STATUS={}", one_line(status)))
    }

    /// `STOPPING=1` with a status line.
    pub fn stopping(&self, status: &str) -> Result<(), NotifyError> {
        self.send(&format!("STOPPING=1\nSTATUS={}", one_line(status)))
    }
}

/// A status value must not contain a newline (it would start another
/// assignment).
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::linux::net::SocketAddrExt;

    fn recv(sock: &UnixDatagram) -> String {
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 4096];
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[test]
    fn without_notify_socket_everything_is_a_no_op() {
        let n = Notifier::from_vars(None, Some(OsStr::new("1000000")), None, 1).unwrap();
        assert!(!n.is_active());
        assert_eq!(n.watchdog_timeout(), None);
        n.ready("x").unwrap();
        n.watchdog().unwrap();
        let n = Notifier::from_vars(Some(OsStr::new("")), None, None, 1).unwrap();
        assert!(!n.is_active());
    }

    #[test]
    fn sends_datagrams_to_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("hde-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let server = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::from_vars(Some(path.as_os_str()), None, None, 1).unwrap();
        assert!(n.is_active());
        n.ready("up\nand running").unwrap();
        assert_eq!(recv(&server), "READY=1\nSTATUS=up and running");
        n.watchdog().unwrap();
        assert_eq!(recv(&server), "WATCHDOG=1");
        n.stopping("bye").unwrap();
        assert_eq!(recv(&server), "STOPPING=1\nSTATUS=bye");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn sends_datagrams_to_an_abstract_socket() {
        let name = format!("hde-notify-test-{}", std::process::id());
        let server =
            UnixDatagram::bind_addr(&SocketAddr::from_abstract_name(name.as_bytes()).unwrap())
                .unwrap();
        let var = format!("@{name}");
        let n = Notifier::from_vars(Some(OsStr::new(&var)), None, None, 1).unwrap();
        n.status("fps 30").unwrap();
        assert_eq!(recv(&server), "STATUS=fps 30");
    }

    #[test]
    fn the_watchdog_is_ours_only_when_watchdog_pid_matches() {
        let s = Some(OsStr::new("@hde-unused"));
        let usec = Some(OsStr::new("2000000"));
        let n = Notifier::from_vars(s, usec, None, 42).unwrap();
        assert_eq!(n.watchdog_timeout(), Some(Duration::from_secs(2)));
        assert_eq!(n.watchdog_interval(), Some(Duration::from_millis(500)));
        let n = Notifier::from_vars(s, usec, Some(OsStr::new("42")), 42).unwrap();
        assert_eq!(n.watchdog_timeout(), Some(Duration::from_secs(2)));
        let n = Notifier::from_vars(s, usec, Some(OsStr::new("43")), 42).unwrap();
        assert_eq!(n.watchdog_timeout(), None);
        assert!(n.is_active());
    }

    #[test]
    fn malformed_variables_are_errors_naming_them() {
        let e = Notifier::from_vars(Some(OsStr::new("relative.sock")), None, None, 1).unwrap_err();
        assert!(
            e.to_string().contains("NOTIFY_SOCKET=\"relative.sock\""),
            "{e}"
        );
        let e = Notifier::from_vars(Some(OsStr::new("@x")), Some(OsStr::new("soon")), None, 1)
            .unwrap_err();
        assert!(e.to_string().contains("WATCHDOG_USEC=\"soon\""), "{e}");
    }
}
