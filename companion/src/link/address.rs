//! Link endpoints as address strings, as MAVProxy and mavlink-router write them.

use std::fmt;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::str::FromStr;

/// The forms [`Address::from_str`] accepts, for error messages and `--help`.
pub const ADDRESS_FORMS: &str = "tcp:HOST:PORT (connect), udpin:IP:PORT (listen, reply to the \
     last sender), udpout:IP:PORT (send to), serial:DEVICE:BAUD (e.g. serial:/dev/ttyUSB0:57600)";

/// Where a link connects.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Address {
    /// Connect to a TCP server (the SITL bridge, mavlink-router's TCP server).
    Tcp { host: String, port: u16 },
    /// Listen on a UDP address; replies go to the last peer heard.
    UdpIn(SocketAddr),
    /// Send to a UDP address; replies from it are read.
    UdpOut(SocketAddr),
    /// A serial device (autopilot TELEM port, XBee in transparent mode), baud rate in bit/s.
    Serial { path: PathBuf, baud: u32 },
}

/// Why an address string was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("address `{text}`: {reason}; expected one of {ADDRESS_FORMS}")]
pub struct AddressError {
    /// The text as given.
    pub text: String,
    /// What was wrong with it.
    pub reason: String,
}

impl Address {
    /// True for byte-stream transports (TCP, serial), which the RF front-end needs.
    pub fn is_stream(&self) -> bool {
        matches!(self, Address::Tcp { .. } | Address::Serial { .. })
    }
}

fn err(text: &str, reason: impl Into<String>) -> AddressError {
    AddressError {
        text: text.to_string(),
        reason: reason.into(),
    }
}

/// `HOST:PORT` (or `[V6]:PORT`) split at the last colon.
fn split_host_port<'a>(text: &str, rest: &'a str) -> Result<(&'a str, u16), AddressError> {
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| err(text, "missing `:PORT`"))?;
    let host = host
        .strip_prefix('[')
        .and_then(|h| h.strip_suffix(']'))
        .unwrap_or(host);
    if host.is_empty() {
        return Err(err(text, "missing host"));
    }
    let port = port
        .parse::<u16>()
        .map_err(|_| err(text, format!("port `{port}` is not a number in 0..=65535")))?;
    Ok((host, port))
}

fn socket_addr(text: &str, rest: &str) -> Result<SocketAddr, AddressError> {
    let (host, port) = split_host_port(text, rest)?;
    if let Ok(ip) = host.parse::<std::net::IpAddr>() {
        return Ok(SocketAddr::new(ip, port));
    }
    // Names (e.g. `localhost`) resolve once, here: a UDP endpoint is one address.
    (host, port)
        .to_socket_addrs()
        .map_err(|e| err(text, format!("cannot resolve host `{host}`: {e}")))?
        .next()
        .ok_or_else(|| err(text, format!("host `{host}` has no address")))
}

impl FromStr for Address {
    type Err = AddressError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let (scheme, rest) = text
            .split_once(':')
            .ok_or_else(|| err(text, "missing the `KIND:` prefix"))?;
        match scheme.to_ascii_lowercase().as_str() {
            "tcp" => {
                let (host, port) = split_host_port(text, rest)?;
                if port == 0 {
                    return Err(err(text, "TCP port 0 cannot be connected to"));
                }
                Ok(Address::Tcp {
                    host: host.to_string(),
                    port,
                })
            }
            "udpin" => Ok(Address::UdpIn(socket_addr(text, rest)?)),
            "udpout" => {
                let a = socket_addr(text, rest)?;
                if a.port() == 0 || a.ip().is_unspecified() {
                    return Err(err(
                        text,
                        "udpout needs a destination address and a port other than 0",
                    ));
                }
                Ok(Address::UdpOut(a))
            }
            "serial" => {
                let (path, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| err(text, "missing `:BAUD`"))?;
                if path.is_empty() {
                    return Err(err(text, "missing device path"));
                }
                let baud =
                    baud.parse::<u32>().ok().filter(|b| *b > 0).ok_or_else(|| {
                        err(text, format!("baud `{baud}` is not a positive number"))
                    })?;
                Ok(Address::Serial {
                    path: PathBuf::from(path),
                    baud,
                })
            }
            other => Err(err(text, format!("unknown kind `{other}`"))),
        }
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::Tcp { host, port } if host.contains(':') => write!(f, "tcp:[{host}]:{port}"),
            Address::Tcp { host, port } => write!(f, "tcp:{host}:{port}"),
            Address::UdpIn(a) => write!(f, "udpin:{a}"),
            Address::UdpOut(a) => write!(f, "udpout:{a}"),
            Address::Serial { path, baud } => write!(f, "serial:{}:{baud}", path.display()),
        }
    }
}

impl serde::Serialize for Address {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Address {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_four_forms_parse_and_round_trip() {
        let cases = [
            (
                "tcp:127.0.0.1:5762",
                Address::Tcp {
                    host: "127.0.0.1".into(),
                    port: 5762,
                },
            ),
            (
                "udpin:0.0.0.0:14550",
                Address::UdpIn("0.0.0.0:14550".parse().unwrap()),
            ),
            (
                "udpout:127.0.0.1:14550",
                Address::UdpOut("127.0.0.1:14550".parse().unwrap()),
            ),
            (
                "serial:/dev/ttyUSB0:57600",
                Address::Serial {
                    path: "/dev/ttyUSB0".into(),
                    baud: 57600,
                },
            ),
            (
                "tcp:[::1]:5760",
                Address::Tcp {
                    host: "::1".into(),
                    port: 5760,
                },
            ),
            (
                "udpout:[::1]:14550",
                Address::UdpOut("[::1]:14550".parse().unwrap()),
            ),
        ];
        for (text, want) in cases {
            let got: Address = text.parse().unwrap();
            assert_eq!(got, want, "{text}");
            assert_eq!(got.to_string(), text);
            assert_eq!(got.to_string().parse::<Address>().unwrap(), want);
        }
    }

    #[test]
    fn host_names_are_kept_for_tcp() {
        let a: Address = "tcp:localhost:5762".parse().unwrap();
        assert_eq!(
            a,
            Address::Tcp {
                host: "localhost".into(),
                port: 5762
            }
        );
    }

    #[test]
    fn bad_addresses_name_the_text_and_the_forms() {
        for (text, reason) in [
            ("127.0.0.1:5762", "unknown kind `127.0.0.1`"),
            ("tcp:127.0.0.1", "missing `:PORT`"),
            ("tcp:127.0.0.1:70000", "port `70000`"),
            ("tcp::5762", "missing host"),
            ("tcp:127.0.0.1:0", "port 0"),
            ("udpin:nonsense.invalid.:1", "cannot resolve"),
            ("udpout:0.0.0.0:14550", "destination"),
            ("serial:/dev/ttyUSB0", "missing `:BAUD`"),
            ("serial:/dev/ttyUSB0:fast", "baud `fast`"),
            ("serial::57600", "missing device path"),
            ("ttyUSB0", "missing the `KIND:` prefix"),
        ] {
            let e = text.parse::<Address>().unwrap_err();
            let msg = e.to_string();
            assert!(msg.contains(&format!("`{text}`")), "{msg}");
            assert!(msg.contains(reason), "{text}: {msg}");
            assert!(msg.contains("serial:DEVICE:BAUD"), "{msg}");
        }
    }

    #[test]
    fn serde_uses_the_string_form() {
        #[derive(serde::Deserialize, serde::Serialize)]
        struct C {
            a: Address,
        }
        let c: C = toml::from_str("a = \"udpin:0.0.0.0:14550\"").unwrap();
        assert_eq!(c.a, Address::UdpIn("0.0.0.0:14550".parse().unwrap()));
        let e = toml::from_str::<C>("a = \"udp:1\"")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("unknown kind `udp`"), "{e}");
        assert!(e.contains("line 1"), "{e}");
    }
}
