//! Link addresses, parsed and printed in one place (sans-IO; [`crate::link`] opens them):
//!
//! | address | receives | sends |
//! |---|---|---|
//! | `udp://HOST:PORT` | binds HOST:PORT | to HOST:PORT (broadcast allowed) |
//! | `udp://GROUP:PORT?iface=ADDR` (224/4, ff00::/8) | joins GROUP on ADDR | to GROUP via ADDR |
//! | `serial:///dev/PATH?baud=N` | reads the device | writes it |
//! | `tcp://HOST:PORT` | connects, reconnects with back-off | the same |
//! | `tcp-server://HOST:PORT` | accepts writers (16 at most), merges their whole lines | accepts readers (16 at most), each gets all |
//! | `gpsd://HOST[:PORT][?nmea][&device=PATH]` | gpsd's TPV/ATT (or its NMEA) | — |
//! | `file://PATH[?rate=R]` | replays a log (R × its own timing; 0: at once) | writes a log |

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use thiserror::Error;

/// Slowest replay accepted, × the log's own pace: a thousandth (a one-hour log over six weeks).
/// Slower is a typo, and at 1e-300 a log's times overflow any clock a replay could wait on.
pub const MIN_REPLAY_RATE: f64 = 1e-3;
/// Fastest replay accepted other than 0 (as fast as it can be read), × the log's own pace.
pub const MAX_REPLAY_RATE: f64 = 1e6;

/// Baud rate of a `serial://` address without `?baud=`: 9600, the ADAM-4000 modules' factory
/// rate and a common receiver port rate (NMEA 0183's own is 4800).
pub const DEFAULT_BAUD: u32 = 9600;
/// gpsd's registered port.
pub const GPSD_PORT: u16 = 2947;

/// Every scheme, for messages and `--help`.
pub const SCHEMES: &str = "udp://HOST:PORT[?iface=ADDR], serial:///dev/PATH?baud=N, \
tcp://HOST:PORT, tcp-server://HOST:PORT, gpsd://HOST[:PORT][?nmea][&device=PATH], \
file://PATH[?rate=R]";

/// The link table every program's `--help` ends with.
pub const LINKS_HELP: &str = "\
Links (any input or output above):
  udp://HOST:PORT            receive: bind HOST:PORT; send: to HOST:PORT (255.255.255.255 or a
                             subnet's broadcast address allowed)
  udp://…?bind=IP:PORT       send from this address; ?from=IP:PORT: receive from it only
                             (others are counted as foreign and dropped)
  udp://GROUP:PORT?iface=IP  multicast (224.0.0.0/4, ff00::/8): join GROUP on the interface with
                             address IP (default: the kernel's choice) / send to it from there
  serial:///dev/PATH?baud=N  a serial device (default 9600 baud)
  tcp://HOST:PORT            connect, and reconnect with back-off (0.1 s doubling to 5 s, back
                             to 0.1 s only after a connection that lasted 5 s) when the server
                             goes away, or is silent for 20 s; what is sent meanwhile is dropped
  tcp-server://HOST:PORT     listen (NMEA over TCP's usual port: 10110), 16 connections at most:
                             at the cap the oldest idle one makes room for a newcomer, which is
                             refused if every one is live; send: every reader gets the stream,
                             a reader 256 chunks behind is dropped; receive: every writer's
                             whole lines (a writer silent for 20 s is closed; a second writer
                             sending while another is live is warned of and counted)
  gpsd://HOST[:PORT]         a running gpsd (port 2947): its TPV reports as fixes, ATT as
                             heading (receive only); options ?nmea (the NMEA it relays
                             instead) and ?device=PATH (one of its devices), joined by &
                             (tcp, tcp-server and gpsd inputs keep at most two epochs unread: a
                             reader that fell behind gets the newest, not the backlog)
  file://PATH?rate=R         receive: replay a log at R times its own timing (default 1; 0: as
                             fast as it can be read), ending at its end; send: write a log";

/// Why a string is not a link address; both variants name the address as given.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum AddressError {
    /// No `SCHEME://`, or a scheme not in [`SCHEMES`].
    #[error("link address {addr:?}: unknown scheme (use one of {SCHEMES})")]
    UnknownScheme {
        /// The address as given.
        addr: String,
    },
    /// A known scheme whose host, port, path or options are wrong.
    #[error("link address {addr:?}: {what}")]
    Malformed {
        /// The address as given.
        addr: String,
        /// What is wrong with it, e.g. `"missing :PORT"`.
        what: String,
    },
}

/// Where a link's bytes go or come from, parsed from (and printed back as) a `SCHEME://`
/// address; `crate::link` opens it (with the `io` feature).
#[derive(Debug, Clone, PartialEq)]
pub enum LinkAddress {
    /// Unicast, broadcast (`255.255.255.255`, or a subnet's) or multicast (the host is a
    /// group; `iface` is the local address of the interface to join it on and send it from).
    Udp {
        /// Receiving: the local address to bind, or the multicast group to join; sending: the
        /// destination (unicast, broadcast or group). A name, an IPv4 or an IPv6 address
        /// (printed in brackets).
        host: String,
        /// UDP port: the one bound when receiving, the destination's when sending.
        port: u16,
        /// Multicast only: the IP address of the local interface to join the group on and
        /// send from; `None` leaves the choice to the kernel.
        iface: Option<String>,
        /// Sending: the local address to send from (so a receiver can name it in `from`).
        bind: Option<std::net::SocketAddr>,
        /// Receiving: the only sender accepted; datagrams from anyone else are counted
        /// (`foreign`) and dropped.
        from: Option<std::net::SocketAddr>,
    },
    /// A serial device (a real port, a USB adapter or a pty), read and written directly.
    Serial {
        /// Absolute path of the device, e.g. `/dev/ttyUSB0` or `/dev/pts/3`.
        path: PathBuf,
        /// Line rate, bit/s (> 0; [`DEFAULT_BAUD`] unless given). A pty ignores it, so any
        /// wire-time realism is paced by [`crate::serial_line`].
        baud: u32,
    },
    /// A TCP client: connects to a server, and reconnects with back-off when it goes away.
    Tcp {
        /// The server's host name or IP address.
        host: String,
        /// The server's port.
        port: u16,
    },
    /// A TCP server: listens (at most `live_input::MAX_CONNECTIONS` at once); sending, every
    /// connected reader gets the stream; receiving, the whole lines every connected writer
    /// sends are merged.
    TcpServer {
        /// The local address to listen on (`0.0.0.0` or `[::]` for every interface).
        host: String,
        /// The port to listen on (NMEA over TCP usually 10110).
        port: u16,
    },
    /// A running gpsd: its JSON reports (TPV as fixes, ATT as heading), or with `nmea` the
    /// NMEA it relays from its devices; `device` picks one of them.
    Gpsd {
        /// The host gpsd runs on.
        host: String,
        /// gpsd's port, [`GPSD_PORT`] unless given.
        port: u16,
        /// `?nmea`: watch the devices' NMEA as gpsd relays it, instead of its JSON reports.
        nmea: bool,
        /// `device=PATH`: the one gpsd device to watch; `None` watches all.
        device: Option<String>,
    },
    /// A log file: replayed at `rate` times its own timing (0: as fast as it can be read)
    /// when received from, written when sent to.
    File {
        /// The log's path, as given (relative to the working directory unless absolute).
        path: PathBuf,
        /// Replay speed as a multiple of the log's own timing, 0–1e6 (default 1; 0: as fast
        /// as it can be read); unused when writing.
        rate: f64,
    },
}

/// What the bytes of a link are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Carries {
    /// NMEA 0183 lines, or whatever framed bytes the reader expects (command frames).
    Bytes,
    /// gpsd's JSON reports, one per line.
    GpsdJson,
}

impl LinkAddress {
    /// What the link's bytes are: gpsd's JSON for a `gpsd://` address without `?nmea`, raw
    /// bytes for every other.
    pub fn carries(&self) -> Carries {
        match self {
            LinkAddress::Gpsd { nmea: false, .. } => Carries::GpsdJson,
            _ => Carries::Bytes,
        }
    }

    /// Whether a datagram is a message (UDP) rather than part of a byte stream.
    pub fn is_datagram(&self) -> bool {
        matches!(self, LinkAddress::Udp { .. })
    }
}

fn host_port(f: &mut fmt::Formatter<'_>, scheme: &str, host: &str, port: u16) -> fmt::Result {
    if host.contains(':') {
        write!(f, "{scheme}://[{host}]:{port}")
    } else {
        write!(f, "{scheme}://{host}:{port}")
    }
}

impl fmt::Display for LinkAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkAddress::Udp {
                host,
                port,
                iface,
                bind,
                from,
            } => {
                host_port(f, "udp", host, *port)?;
                let mut sep = '?';
                for (k, v) in [
                    ("iface", iface.clone()),
                    ("bind", bind.map(|b| b.to_string())),
                    ("from", from.map(|b| b.to_string())),
                ] {
                    if let Some(v) = v {
                        write!(f, "{sep}{k}={v}")?;
                        sep = '&';
                    }
                }
                Ok(())
            }
            LinkAddress::Serial { path, baud } => {
                write!(f, "serial://{}?baud={baud}", path.display())
            }
            LinkAddress::Tcp { host, port } => host_port(f, "tcp", host, *port),
            LinkAddress::TcpServer { host, port } => host_port(f, "tcp-server", host, *port),
            LinkAddress::Gpsd {
                host,
                port,
                nmea,
                device,
            } => {
                host_port(f, "gpsd", host, *port)?;
                let mut sep = '?';
                if *nmea {
                    write!(f, "{sep}nmea")?;
                    sep = '&';
                }
                match device {
                    Some(d) => write!(f, "{sep}device={d}"),
                    None => Ok(()),
                }
            }
            LinkAddress::File { path, rate } => write!(f, "file://{}?rate={rate}", path.display()),
        }
    }
}

/// `HOST:PORT`, `[V6]:PORT`, or with `default_port` just `HOST`.
fn split_host_port(
    rest: &str,
    default_port: Option<u16>,
    malformed: &dyn Fn(&str) -> AddressError,
) -> Result<(String, u16), AddressError> {
    let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
        let (h, p) = v6
            .split_once(']')
            .ok_or_else(|| malformed("unclosed [ in IPv6 host"))?;
        (h, p.strip_prefix(':'))
    } else {
        match rest.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (rest, None),
        }
    };
    if host.is_empty() {
        return Err(malformed("missing HOST"));
    }
    let port = match (port, default_port) {
        (Some(p), _) => p
            .parse()
            .map_err(|_| malformed("PORT is not a number from 0 to 65535"))?,
        (None, Some(d)) => d,
        (None, None) => return Err(malformed("missing :PORT")),
    };
    Ok((host.to_string(), port))
}

/// `key=value` (or a bare `key`) options after `?`, joined by `&`.
fn options(query: &str) -> impl Iterator<Item = (&str, Option<&str>)> {
    query
        .split('&')
        .filter(|s| !s.is_empty())
        .map(|kv| match kv.split_once('=') {
            Some((k, v)) => (k, Some(v)),
            None => (kv, None),
        })
}

impl FromStr for LinkAddress {
    type Err = AddressError;

    fn from_str(addr: &str) -> Result<Self, AddressError> {
        let malformed = |what: &str| AddressError::Malformed {
            addr: addr.to_string(),
            what: what.to_string(),
        };
        let Some((scheme, rest)) = addr.split_once("://") else {
            return Err(AddressError::UnknownScheme {
                addr: addr.to_string(),
            });
        };
        let (target, query) = rest.split_once('?').unwrap_or((rest, ""));
        let unknown =
            |k: &str, allowed: &str| malformed(&format!("unknown option {k:?} ({allowed})"));
        match scheme {
            "udp" => {
                let (host, port) = split_host_port(target, None, &malformed)?;
                let (mut iface, mut bind, mut from) = (None, None, None);
                let socket = |v: Option<&str>, what: &str| {
                    v.and_then(|v| v.parse::<std::net::SocketAddr>().ok())
                        .ok_or_else(|| malformed(&format!("{what} must be IP:PORT")))
                };
                for (k, v) in options(query) {
                    match (k, v) {
                        ("iface", Some(v)) if v.parse::<std::net::IpAddr>().is_ok() => {
                            iface = Some(v.to_string())
                        }
                        ("iface", _) => {
                            return Err(malformed("iface must be a local IP address"));
                        }
                        ("bind", v) => bind = Some(socket(v, "bind")?),
                        ("from", v) => from = Some(socket(v, "from")?),
                        _ => return Err(unknown(k, "iface=ADDR, bind=IP:PORT, from=IP:PORT")),
                    }
                }
                Ok(LinkAddress::Udp {
                    host,
                    port,
                    iface,
                    bind,
                    from,
                })
            }
            "tcp" | "tcp-server" => {
                let (host, port) = split_host_port(target, None, &malformed)?;
                if let Some((k, _)) = options(query).next() {
                    return Err(unknown(k, "none are taken"));
                }
                Ok(if scheme == "tcp" {
                    LinkAddress::Tcp { host, port }
                } else {
                    LinkAddress::TcpServer { host, port }
                })
            }
            "gpsd" => {
                let (host, port) = split_host_port(target, Some(GPSD_PORT), &malformed)?;
                let (mut nmea, mut device) = (false, None);
                for (k, v) in options(query) {
                    match (k, v) {
                        ("nmea", None | Some("true" | "1")) => nmea = true,
                        ("device", Some(d)) if !d.is_empty() => device = Some(d.to_string()),
                        _ => return Err(unknown(k, "nmea, device=PATH")),
                    }
                }
                Ok(LinkAddress::Gpsd {
                    host,
                    port,
                    nmea,
                    device,
                })
            }
            "serial" => {
                if !target.starts_with('/') {
                    return Err(malformed(
                        "the device must be an absolute path, as in serial:///dev/ttyUSB0",
                    ));
                }
                let mut baud = DEFAULT_BAUD;
                for (k, v) in options(query) {
                    match (k, v) {
                        ("baud", Some(v)) => {
                            baud = v
                                .parse()
                                .ok()
                                .filter(|&b| b > 0)
                                .ok_or_else(|| malformed("baud must be a positive integer"))?;
                        }
                        _ => return Err(unknown(k, "only baud=N")),
                    }
                }
                Ok(LinkAddress::Serial {
                    path: PathBuf::from(target),
                    baud,
                })
            }
            "file" => {
                if target.is_empty() {
                    return Err(malformed("missing PATH"));
                }
                let mut rate = 1.0;
                for (k, v) in options(query) {
                    match (k, v) {
                        ("rate", Some(v)) => {
                            rate = v
                                .parse::<f64>()
                                .ok()
                                .filter(|&r| {
                                    r == 0.0 || (MIN_REPLAY_RATE..=MAX_REPLAY_RATE).contains(&r)
                                })
                                .ok_or_else(|| {
                                    malformed(
                                        "rate must be 0 (as fast as possible) or a number from \
                                         0.001 to 1e6",
                                    )
                                })?;
                        }
                        _ => return Err(unknown(k, "only rate=R")),
                    }
                }
                Ok(LinkAddress::File {
                    path: PathBuf::from(target),
                    rate,
                })
            }
            _ => Err(AddressError::UnknownScheme {
                addr: addr.to_string(),
            }),
        }
    }
}

/// A suite sensor's name on a command line (`gnss2`, `gyro`, …): letters, digits, `-` and `_`,
/// so it can stand in a file name and an error message as it is.
pub fn check_sensor_name(name: &str) -> Result<(), String> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(format!(
            "{name:?} is no sensor name (letters, digits, - and _)"
        ));
    }
    Ok(())
}

/// The names an error offers instead of a wrong one, `a, b, c`, or `none`.
pub fn names_or_none<'a>(names: impl IntoIterator<Item = &'a str>) -> String {
    let list: Vec<&str> = names.into_iter().collect();
    if list.is_empty() {
        "none".to_string()
    } else {
        list.join(", ")
    }
}

/// `NAME=ADDR`: a suite sensor's name and its link, the form the plant's `--sensor` and the
/// controller's `--reference` share; `example` is shown when the `=` is missing.
pub fn parse_named_link(s: &str, example: &str) -> Result<(String, LinkAddress), String> {
    let (name, addr) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected NAME=ADDR, e.g. {example}"))?;
    check_sensor_name(name)?;
    let addr = addr
        .parse::<LinkAddress>()
        .map_err(|e| format!("{addr}: {e}"))?;
    Ok((name.to_string(), addr))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_print_back_and_errors_name_the_address() {
        let p = |s: &str| s.parse::<LinkAddress>().unwrap();
        assert_eq!(
            p("udp://127.0.0.1:10110"),
            LinkAddress::Udp {
                host: "127.0.0.1".into(),
                port: 10110,
                iface: None,
                bind: None,
                from: None,
            }
        );
        assert_eq!(
            p("serial:///dev/ttyUSB0?baud=115200"),
            LinkAddress::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 115_200
            }
        );
        assert_eq!(
            p("gpsd://localhost"),
            LinkAddress::Gpsd {
                host: "localhost".into(),
                port: 2947,
                nmea: false,
                device: None
            }
        );
        assert_eq!(p("gpsd://localhost").carries(), Carries::GpsdJson);
        assert_eq!(p("gpsd://h:5?nmea").carries(), Carries::Bytes);
        assert_eq!(
            p("file://logs/a.nmea?rate=0"),
            LinkAddress::File {
                path: "logs/a.nmea".into(),
                rate: 0.0
            }
        );
        for s in [
            "udp://[::1]:5",
            "udp://239.255.10.110:10110?iface=127.0.0.1",
            "udp://127.0.0.1:10120?bind=127.0.0.1:40001",
            "udp://127.0.0.1:10120?from=127.0.0.1:40001",
            "tcp://gw.local:10110",
            "tcp-server://0.0.0.0:10110",
            "tcp-server://[::]:10110",
            "gpsd://127.0.0.1:2948?nmea&device=/dev/ttyUSB0",
            "gpsd://127.0.0.1:2947?device=/dev/ttyUSB0",
            "file:///var/log/gps.nmea?rate=2.5",
            "serial:///dev/ttyS0?baud=4800",
        ] {
            assert_eq!(p(s).to_string(), s);
        }
        for bad in [
            "ftp://x:1",
            "x:1",
            "udp://host",
            "udp://:4",
            "udp://h:99999",
            "udp://h:1?iface=eth0",
            "udp://h:1?ttl=3",
            "udp://h:1?from=localhost:5",
            "udp://h:1?bind",
            "tcp://h",
            "tcp-server://h:1?x=1",
            "gpsd://:2947",
            "gpsd://h?json=false",
            "serial://dev/tty",
            "serial:///dev/t?baud=x",
            "serial:///dev/t?parity=n",
            "file://",
            "file://a?rate=-1",
            "file://a?rate=NaN",
            "file://a?rate=1e-300",
            "file://a?rate=inf",
            "file://a?rate=2e6",
            "file://a?speed=2",
        ] {
            let e = bad.parse::<LinkAddress>().unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
    }
}
