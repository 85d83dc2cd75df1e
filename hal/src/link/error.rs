//! Link errors: one enum per operation, each mapped to a small [`ErrorKind`].

use std::io;
use std::net::SocketAddr;

/// Coarse class of a link failure, for callers that only need to react.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// Nothing arrived (or connected) in time.
    Timeout,
    /// The peer or device went away.
    Disconnected,
    /// The device or host does not exist.
    NotFound,
    PermissionDenied,
    AddressInUse,
    /// The configuration cannot be used as given.
    Config,
    /// Any other operating-system error.
    Io,
}

impl ErrorKind {
    pub fn from_io(e: &io::Error) -> Self {
        use io::ErrorKind as K;
        match e.kind() {
            K::TimedOut | K::WouldBlock => Self::Timeout,
            K::NotFound => Self::NotFound,
            K::PermissionDenied => Self::PermissionDenied,
            K::AddrInUse | K::AddrNotAvailable => Self::AddressInUse,
            K::ConnectionRefused
            | K::ConnectionReset
            | K::ConnectionAborted
            | K::BrokenPipe
            | K::NotConnected
            | K::UnexpectedEof => Self::Disconnected,
            _ => Self::Io,
        }
    }
}

/// Why [`super::Link::start`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot bind UDP socket {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        #[source]
        source: io::Error,
    },
    #[error("link config unusable: {0}")]
    Config(&'static str),
}

impl LinkError {
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::Bind { source, .. } => ErrorKind::from_io(source),
            Self::Config(_) => ErrorKind::Config,
        }
    }
}

/// Why opening, reading or writing the transport failed (the link task
/// retries these; they surface in logs and metrics).
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("cannot open {what}: {source}")]
    Open {
        what: &'static str,
        #[source]
        source: io::Error,
    },
    #[error("{what} closed by peer")]
    Closed { what: &'static str },
    #[error("{what} i/o: {source}")]
    Io {
        what: &'static str,
        #[source]
        source: io::Error,
    },
}

impl TransportError {
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::Open { source, .. } | Self::Io { source, .. } => ErrorKind::from_io(source),
            Self::Closed { .. } => ErrorKind::Disconnected,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_errors_map_to_kinds() {
        let e = |k| io::Error::new(k, "x");
        assert_eq!(
            ErrorKind::from_io(&e(io::ErrorKind::TimedOut)),
            ErrorKind::Timeout
        );
        assert_eq!(
            ErrorKind::from_io(&e(io::ErrorKind::ConnectionRefused)),
            ErrorKind::Disconnected
        );
        assert_eq!(
            ErrorKind::from_io(&e(io::ErrorKind::NotFound)),
            ErrorKind::NotFound
        );
        let t = TransportError::Closed { what: "tcp" };
        assert_eq!(t.kind(), ErrorKind::Disconnected);
    }
}
