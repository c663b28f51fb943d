//! Link addresses, parsed and opened in one place: `udp://HOST:PORT` and
//! `serial:///dev/PATH?baud=N`. A link moves bytes one way or both; what the bytes mean
//! (NMEA lines, command frames) is the framers' business, the same over UDP and serial.
//!
//! UDP roles: a receiving link binds HOST:PORT; a sending link sends to HOST:PORT from an
//! ephemeral port. A serial link does both on the one device.

use std::fmt;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::str::FromStr;

use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio_serial::{SerialPortBuilderExt, SerialStream};

pub const DEFAULT_BAUD: u32 = 9600;

#[derive(Debug, Error)]
pub enum LinkError {
    #[error(
        "link address {addr:?}: unknown scheme (use udp://HOST:PORT or serial:///dev/PATH?baud=N)"
    )]
    UnknownScheme { addr: String },
    #[error("link address {addr:?}: {what}")]
    Malformed { addr: String, what: String },
    #[error("link {addr}: cannot resolve or bind: {source}")]
    Udp {
        addr: String,
        source: std::io::Error,
    },
    #[error("link {addr}: cannot open the serial device: {source}")]
    Serial {
        addr: String,
        source: tokio_serial::Error,
    },
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkAddress {
    Udp { host: String, port: u16 },
    Serial { path: PathBuf, baud: u32 },
}

impl fmt::Display for LinkAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkAddress::Udp { host, port } if host.contains(':') => {
                write!(f, "udp://[{host}]:{port}")
            }
            LinkAddress::Udp { host, port } => write!(f, "udp://{host}:{port}"),
            LinkAddress::Serial { path, baud } => {
                write!(f, "serial://{}?baud={baud}", path.display())
            }
        }
    }
}

impl FromStr for LinkAddress {
    type Err = LinkError;

    fn from_str(addr: &str) -> Result<Self, LinkError> {
        let malformed = |what: &str| LinkError::Malformed {
            addr: addr.to_string(),
            what: what.to_string(),
        };
        if let Some(rest) = addr.strip_prefix("udp://") {
            let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
                let (h, p) = v6
                    .split_once(']')
                    .ok_or_else(|| malformed("unclosed [ in IPv6 host"))?;
                (
                    h,
                    p.strip_prefix(':')
                        .ok_or_else(|| malformed("missing :PORT"))?,
                )
            } else {
                rest.rsplit_once(':')
                    .ok_or_else(|| malformed("missing :PORT"))?
            };
            if host.is_empty() {
                return Err(malformed("missing HOST"));
            }
            let port: u16 = port
                .parse()
                .map_err(|_| malformed("PORT is not a number from 0 to 65535"))?;
            Ok(LinkAddress::Udp {
                host: host.to_string(),
                port,
            })
        } else if let Some(rest) = addr.strip_prefix("serial://") {
            let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
            if !path.starts_with('/') {
                return Err(malformed(
                    "the device must be an absolute path, as in serial:///dev/ttyUSB0",
                ));
            }
            let mut baud = DEFAULT_BAUD;
            for kv in query.split('&').filter(|s| !s.is_empty()) {
                match kv.split_once('=') {
                    Some(("baud", v)) => {
                        baud = v
                            .parse()
                            .ok()
                            .filter(|&b| b > 0)
                            .ok_or_else(|| malformed("baud must be a positive integer"))?;
                    }
                    _ => return Err(malformed(&format!("unknown option {kv:?} (only baud=N)"))),
                }
            }
            Ok(LinkAddress::Serial {
                path: PathBuf::from(path),
                baud,
            })
        } else {
            Err(LinkError::UnknownScheme {
                addr: addr.to_string(),
            })
        }
    }
}

/// Which way a UDP link faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Receive,
    Send,
}

/// An open link.
pub enum Link {
    Udp {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
        name: String,
    },
    Serial {
        port: SerialStream,
        name: String,
    },
}

impl Link {
    pub async fn open(addr: &LinkAddress, role: Role) -> Result<Link, LinkError> {
        let name = addr.to_string();
        match addr {
            LinkAddress::Udp { host, port } => {
                let target = tokio::net::lookup_host((host.as_str(), *port))
                    .await
                    .map_err(|source| LinkError::Udp {
                        addr: name.clone(),
                        source,
                    })?
                    .next()
                    .ok_or_else(|| LinkError::Udp {
                        addr: name.clone(),
                        source: std::io::Error::other("no address"),
                    })?;
                let (bind, peer) = match role {
                    Role::Receive => (target, None),
                    Role::Send if target.is_ipv4() => {
                        ("0.0.0.0:0".parse().expect("literal"), Some(target))
                    }
                    Role::Send => ("[::]:0".parse().expect("literal"), Some(target)),
                };
                let socket = UdpSocket::bind(bind)
                    .await
                    .map_err(|source| LinkError::Udp {
                        addr: name.clone(),
                        source,
                    })?;
                Ok(Link::Udp { socket, peer, name })
            }
            LinkAddress::Serial { path, baud } => {
                let port = tokio_serial::new(path.to_string_lossy(), *baud)
                    .open_native_async()
                    .map_err(|source| LinkError::Serial {
                        addr: name.clone(),
                        source,
                    })?;
                Ok(Link::Serial { port, name })
            }
        }
    }

    /// Wraps an already open serial stream (e.g. one end of a pty pair).
    pub fn from_serial(port: SerialStream, name: impl Into<String>) -> Link {
        Link::Serial {
            port,
            name: name.into(),
        }
    }

    pub fn name(&self) -> &str {
        match self {
            Link::Udp { name, .. } | Link::Serial { name, .. } => name,
        }
    }

    /// The local address of a UDP link (to learn an ephemeral port).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Link::Udp { socket, .. } => socket.local_addr().ok(),
            Link::Serial { .. } => None,
        }
    }

    /// Receives the next chunk of bytes (one datagram, or what the serial port has).
    /// Returns 0 only at the end of a serial stream.
    pub async fn recv(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Link::Udp { socket, .. } => socket.recv(buf).await,
            Link::Serial { port, .. } => port.read(buf).await,
        }
    }

    /// Sends bytes: one datagram to the peer, or written whole to the serial port.
    pub async fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Link::Udp {
                socket,
                peer: Some(p),
                ..
            } => socket.send_to(bytes, *p).await.map(|_| ()),
            Link::Udp {
                peer: None, name, ..
            } => Err(std::io::Error::other(format!(
                "link {name} was opened for receiving"
            ))),
            Link::Serial { port, .. } => port.write_all(bytes).await,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_and_errors_name_the_address() {
        assert_eq!(
            "udp://127.0.0.1:10110".parse::<LinkAddress>().unwrap(),
            LinkAddress::Udp {
                host: "127.0.0.1".into(),
                port: 10110
            }
        );
        assert_eq!(
            "serial:///dev/ttyUSB0?baud=115200"
                .parse::<LinkAddress>()
                .unwrap(),
            LinkAddress::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 115_200
            }
        );
        assert_eq!(
            "udp://[::1]:5".parse::<LinkAddress>().unwrap().to_string(),
            "udp://[::1]:5"
        );
        for bad in [
            "tcp://x:1",
            "udp://host",
            "udp://:4",
            "udp://h:99999",
            "serial://dev/tty",
            "serial:///dev/t?baud=x",
            "serial:///dev/t?parity=n",
        ] {
            let e = bad.parse::<LinkAddress>().unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
    }

    #[tokio::test]
    async fn missing_device_is_a_clear_error() {
        let addr: LinkAddress = "serial:///dev/does-not-exist?baud=9600".parse().unwrap();
        let e = Link::open(&addr, Role::Receive)
            .await
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/dev/does-not-exist"), "{e}");
    }
}
