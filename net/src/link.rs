//! Zenoh sessions of a run: the learner's (listening) and a gateway's (connecting), their key
//! expressions, and the endpoint syntax of the command line.
//!
//! Key expressions of run `<run>`:
//!
//! | key | from | to |
//! |---|---|---|
//! | `uavnes/<run>/up` | every gateway | the hub (Hello, Control, Batch, Gone, Ping/Pong, Bye) |
//! | `uavnes/<run>/down/<host>` | the hub | one gateway (Welcome, Refused, Control, Credit, Pong) |
//! | `uavnes/<run>/all` | the hub | every gateway, once per host (Weights, Ping, Control Shutdown) |
//!
//! Multicast scouting is off: a session talks only to the endpoints it is given, never to
//! peers it finds on the network.

use std::path::Path;
use std::time::Duration;

use uavnes_wire::RunId;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// A TCP endpoint as Zenoh writes it: `tcp/HOST:PORT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint(String);

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error(
        "endpoint {0:?}: expected PORT, HOST:PORT or tcp/HOST:PORT (tls/HOST:PORT with the tls feature)"
    )]
    Endpoint(String),
    #[error("zenoh config {path}: {reason}")]
    Config { path: String, reason: String },
    #[error("cannot {what} {endpoint}: {reason}")]
    Open {
        what: &'static str,
        endpoint: String,
        reason: String,
    },
}

impl Endpoint {
    /// `PORT` (127.0.0.1), `HOST:PORT` or `PROTO/HOST:PORT` (`tcp`, or `tls` with the feature).
    pub fn parse(s: &str) -> Result<Endpoint, LinkError> {
        let bad = || LinkError::Endpoint(s.to_string());
        let (proto, addr) = match s.split_once('/') {
            Some((p, a)) => (p, a.to_string()),
            None if s.parse::<u16>().is_ok() => ("tcp", format!("127.0.0.1:{s}")),
            None => ("tcp", s.to_string()),
        };
        if proto != "tcp" && !(cfg!(feature = "tls") && proto == "tls") {
            return Err(bad());
        }
        let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
        let port_ok = port.parse::<u16>().is_ok();
        if host.is_empty() || !port_ok || host.contains(char::is_whitespace) {
            return Err(bad());
        }
        Ok(Endpoint(format!("{proto}/{addr}")))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// True for 127.0.0.0/8, ::1 and localhost.
    pub fn is_loopback(&self) -> bool {
        let host = self.host();
        host == "localhost"
            || host
                .trim_matches(|c| c == '[' || c == ']')
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback())
    }

    fn host(&self) -> &str {
        let addr = self.0.split_once('/').map_or(&*self.0, |(_, a)| a);
        addr.rsplit_once(':').map_or(addr, |(h, _)| h)
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

pub fn up_key(run: &RunId) -> String {
    format!("uavnes/{run}/up")
}

pub fn down_key(run: &RunId, host: &str) -> String {
    format!("uavnes/{run}/down/{host}")
}

pub fn all_key(run: &RunId) -> String {
    format!("uavnes/{run}/all")
}

/// Zenoh's link lease: a link silent this long is closed, which also frees a `put` blocked on
/// it. Matched to `ipc.peer_timeout_ms`, the run's own liveness bound (Zenoh's default: 10 s).
fn config(extra: Option<&Path>, lease: Duration) -> Result<zenoh::Config, LinkError> {
    let mut cfg = match extra {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| LinkError::Config {
            path: p.display().to_string(),
            reason: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    let set = |cfg: &mut zenoh::Config, k: &str, v: &str| {
        cfg.insert_json5(k, v).map_err(|e| LinkError::Config {
            path: extra.map_or("(built in)".into(), |p| p.display().to_string()),
            reason: format!("{k}: {e}"),
        })
    };
    set(&mut cfg, "scouting/multicast/enabled", "false")?;
    let lease_ms = lease.as_millis().clamp(500, 600_000);
    set(&mut cfg, "transport/link/tx/lease", &lease_ms.to_string())?;
    Ok(cfg)
}

/// The learner's session: listens on `ep`, connects nowhere; links silent for `lease` close.
pub fn listen(ep: &Endpoint, extra: Option<&Path>, lease: Duration) -> Result<Session, LinkError> {
    let mut cfg = config(extra, lease)?;
    let open = |reason: String| LinkError::Open {
        what: "listen on",
        endpoint: ep.to_string(),
        reason,
    };
    cfg.insert_json5("mode", "\"peer\"")
        .map_err(|e| open(e.to_string()))?;
    cfg.insert_json5("listen/endpoints", &format!("[\"{ep}\"]"))
        .map_err(|e| open(e.to_string()))?;
    cfg.insert_json5("listen/exit_on_failure", "true")
        .map_err(|e| open(e.to_string()))?;
    zenoh::open(cfg).wait().map_err(|e| open(e.to_string()))
}

/// A gateway's session: a client of the learner at `ep`, trying for `timeout` at start; links
/// silent for `lease` close.
pub fn connect(
    ep: &Endpoint,
    extra: Option<&Path>,
    timeout: Duration,
    lease: Duration,
) -> Result<Session, LinkError> {
    let mut cfg = config(extra, lease)?;
    let open = |reason: String| LinkError::Open {
        what: "connect to",
        endpoint: ep.to_string(),
        reason,
    };
    cfg.insert_json5("mode", "\"client\"")
        .map_err(|e| open(e.to_string()))?;
    cfg.insert_json5("connect/endpoints", &format!("[\"{ep}\"]"))
        .map_err(|e| open(e.to_string()))?;
    cfg.insert_json5("connect/timeout_ms", &timeout.as_millis().to_string())
        .map_err(|e| open(e.to_string()))?;
    zenoh::open(cfg).wait().map_err(|e| open(e.to_string()))
}

/// Encodes `f` into `buf` and puts it on `key`, reliably, waiting while the link is full (a
/// failed put means the session is closing; liveness handles that). Returns the bytes sent.
pub fn put_frame(
    session: &Session,
    key: &str,
    buf: &mut Vec<u8>,
    f: &crate::frame::Frame<'_>,
) -> u64 {
    f.encode(buf);
    put_bytes(session, key, buf);
    buf.len() as u64
}

/// Puts encoded bytes on `key`, reliably, waiting while the link is full (a failed put means
/// the session is closing; liveness handles that).
pub fn put_bytes(session: &Session, key: &str, bytes: &[u8]) {
    let _ = session
        .put(key, bytes.to_vec())
        .congestion_control(CongestionControl::Block)
        .wait();
}

/// Zenoh's own warnings and errors, and the handshakes it refuses (garbage on the port, a
/// peer of another protocol version), one line each on stderr as `uavnes: network: ...`, at
/// most `limit` of them (all are counted in [`zenoh_events`]). Zenoh logs through `tracing` and
/// prints nothing without a subscriber; call once, early, in a process that opens a session.
pub fn report_zenoh_events(limit: u64) {
    const ACCEPT: &str = "zenoh_transport::unicast::establishment::accept";
    zenoh_util::init_log_with_callback(
        |m| {
            let target = m.target();
            (*m.level() <= tracing::Level::WARN && target.starts_with("zenoh"))
                || (*m.level() <= tracing::Level::DEBUG && target == ACCEPT)
        },
        move |r| {
            let text = r.message.unwrap_or_default();
            let first = text.lines().next().unwrap_or("").trim();
            // Zenoh's errors end with the source location they were made at.
            let line = first
                .split(" at /")
                .next()
                .unwrap_or(first)
                .trim_end_matches('.');
            // The accept module's one debug line that is not a refusal.
            if r.target == ACCEPT && line.starts_with("New transport link accepted") {
                return;
            }
            let n = EVENTS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if n < limit {
                if r.target == ACCEPT {
                    eprintln!("uavnes: network: refused a connection: {line}");
                } else {
                    eprintln!("uavnes: network: {line}");
                }
            }
        },
    );
}

static EVENTS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Zenoh warnings and errors seen since [`report_zenoh_events`].
pub fn zenoh_events() -> u64 {
    EVENTS.load(std::sync::atomic::Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse_or_say_why() {
        assert_eq!(
            Endpoint::parse("7447").unwrap().as_str(),
            "tcp/127.0.0.1:7447"
        );
        assert_eq!(
            Endpoint::parse("10.0.0.2:7447").unwrap().as_str(),
            "tcp/10.0.0.2:7447"
        );
        let e = Endpoint::parse("tcp/[::1]:9").unwrap();
        assert!(e.is_loopback());
        assert!(Endpoint::parse("localhost:1").unwrap().is_loopback());
        assert!(!Endpoint::parse("0.0.0.0:1").unwrap().is_loopback());
        for bad in ["", "udp/1.2.3.4:5", "host", "host:99999", ":80", "tcp/x"] {
            assert!(Endpoint::parse(bad).is_err(), "{bad}");
        }
    }
}
