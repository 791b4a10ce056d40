//! Where the server listens. Loopback by default: a viewer on the robot PC itself, or a laptop
//! through an SSH tunnel. Any other address exposes every camera image and state to the network
//! (and, with `--allow-control`, the robot's stop and parameters), so it is said loudly.

use std::net::IpAddr;
use std::str::FromStr;

/// `HOST:PORT` of `--bind`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BindAddr {
    /// Host name or address (IPv6 without brackets).
    pub host: String,
    /// TCP port (0: any free port).
    pub port: u16,
}

impl BindAddr {
    /// Whether only this machine can connect.
    pub fn is_loopback(&self) -> bool {
        self.host.eq_ignore_ascii_case("localhost")
            || self.host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
    }

    /// The warning a non-loopback bind deserves, if any.
    pub fn exposure_warning(&self, allow_control: bool) -> Option<String> {
        (!self.is_loopback()).then(|| {
            format!(
                "live: listening on {self}, not loopback: anyone who can reach this address sees \
                 the cameras and the robot's state{}",
                if allow_control {
                    ", and can stop the robot and change its parameters (--allow-control)"
                } else {
                    ""
                }
            )
        })
    }
}

impl std::fmt::Display for BindAddr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.host.contains(':') {
            write!(f, "[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{}:{}", self.host, self.port)
        }
    }
}

impl FromStr for BindAddr {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (host, port) = s
            .rsplit_once(':')
            .ok_or_else(|| format!("{s:?} is not HOST:PORT (e.g. 127.0.0.1:8765)"))?;
        let port = port
            .parse::<u16>()
            .map_err(|_| format!("{port:?} in {s:?} is not a TCP port (0–65535)"))?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(format!("{s:?} names no host (e.g. 127.0.0.1:{port})"));
        }
        Ok(Self {
            host: host.to_owned(),
            port,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_and_only_loopback_is_quiet() {
        let a: BindAddr = "127.0.0.1:8765".parse().unwrap();
        assert_eq!((a.host.as_str(), a.port), ("127.0.0.1", 8765));
        assert!(a.exposure_warning(true).is_none());
        let v6: BindAddr = "[::1]:9000".parse().unwrap();
        assert!(v6.is_loopback());
        assert_eq!(v6.to_string(), "[::1]:9000");
        let any: BindAddr = "0.0.0.0:8765".parse().unwrap();
        let w = any.exposure_warning(true).unwrap();
        assert!(
            w.contains("0.0.0.0:8765") && w.contains("stop the robot"),
            "{w}"
        );
        assert!(!any.exposure_warning(false).unwrap().contains("stop"));
        assert!("localhost:1".parse::<BindAddr>().unwrap().is_loopback());
        for bad in ["8765", ":8765", "host:99999", "host:x"] {
            assert!(bad.parse::<BindAddr>().is_err(), "{bad}");
        }
    }
}
