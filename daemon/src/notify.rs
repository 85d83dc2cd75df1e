//! The systemd notify protocol (`sd_notify`): datagrams to `$NOTIFY_SOCKET`.
//! Implemented here (a few lines over `AF_UNIX`) rather than linking libsystemd.

use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::PathBuf;
use std::time::Duration;

/// Sends state changes to the service manager; a no-op when not run by systemd.
#[derive(Debug)]
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
}

impl Notifier {
    /// From `$NOTIFY_SOCKET` (a path, or `@name` for the abstract namespace).
    pub fn from_env() -> io::Result<Self> {
        match std::env::var_os("NOTIFY_SOCKET") {
            None => Ok(Self::disabled()),
            Some(s) => Self::to_socket(&s.to_string_lossy()),
        }
    }

    pub fn disabled() -> Self {
        Self { target: None }
    }

    /// Notify a given socket address (tests bind their own).
    pub fn to_socket(addr: &str) -> io::Result<Self> {
        let addr = if let Some(name) = addr.strip_prefix('@') {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(name.as_bytes())?
        } else {
            SocketAddr::from_pathname(PathBuf::from(addr))?
        };
        let sock = UnixDatagram::unbound()?;
        // A full socket buffer must never block a stage: drop the message instead.
        sock.set_nonblocking(true)?;
        Ok(Self {
            target: Some((sock, addr)),
        })
    }

    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// Send one notify message, e.g. `READY=1` or `STATUS=...`.
    pub fn send(&self, msg: &str) -> io::Result<()> {
        if let Some((sock, addr)) = &self.target {
            sock.send_to_addr(msg.as_bytes(), addr)?;
        }
        Ok(())
    }

    pub fn ready(&self) -> io::Result<()> {
        self.send("READY=1")
    }

    pub fn reloading(&self) -> io::Result<()> {
        self.send("RELOADING=1")
    }

    pub fn stopping(&self) -> io::Result<()> {
        self.send("STOPPING=1")
    }

    pub fn watchdog(&self) -> io::Result<()> {
        self.send("WATCHDOG=1")
    }

    /// `STATUS=` text; newlines would start a new assignment, so they are flattened.
    pub fn status(&self, text: &str) -> io::Result<()> {
        self.send(&format!("STATUS={}", text.replace('\n', " ")))
    }
}

/// The watchdog period systemd asks for (`WATCHDOG_USEC`, for this PID only).
pub fn watchdog_from_env() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID") {
        if pid.parse::<u32>().ok() != Some(std::process::id()) {
            return None;
        }
    }
    (usec > 0).then(|| Duration::from_micros(usec))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recv(sock: &UnixDatagram) -> String {
        let mut buf = [0u8; 512];
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[test]
    fn messages_arrive_on_a_real_unix_datagram_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify.sock");
        let server = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::to_socket(path.to_str().unwrap()).unwrap();
        n.ready().unwrap();
        n.status("ACTIVE\nfps=10").unwrap();
        n.watchdog().unwrap();
        assert_eq!(recv(&server), "READY=1");
        assert_eq!(recv(&server), "STATUS=ACTIVE fps=10");
        assert_eq!(recv(&server), "WATCHDOG=1");
    }

    #[test]
    fn abstract_namespace_sockets_work() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("halo-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::to_socket(&format!("@{name}")).unwrap();
        n.stopping().unwrap();
        assert_eq!(recv(&server), "STOPPING=1");
    }

    #[test]
    fn disabled_notifier_is_silent() {
        let n = Notifier::disabled();
        assert!(!n.is_enabled());
        n.ready().unwrap();
    }
}
