//! What crosses the network between a gateway and the learner's hub: one [`Frame`] per Zenoh
//! message, in a little-endian layout of our own (the iceoryx2 headers travel as their
//! `#[repr(C)]` bytes, which every host of a run shares: same build, same format version).
//!
//! ```text
//! magic "UVN1" | kind u8 | 0 0 0 | token u64 | body (by kind)
//! ```
//!
//! `token` proves the sender: the hub hands each gateway a host token in `Welcome` (and the
//! run token its broadcasts carry); a frame whose token the receiver does not know is dropped
//! and counted. [`Frame::decode`] checks every length against the bytes it got and against
//! [`Limits`], so a malformed or oversized message is an error value, never a panic or a read
//! past the buffer.

use uavnes_wire::{ControlMsg, FORMAT_VERSION, TransitionHeader};

pub const MAGIC: [u8; 4] = *b"UVN1";
/// Bytes of the run key a gateway must present.
pub const KEY_BYTES: usize = 32;
const PREFIX: usize = 16;
/// Longest host name.
pub const MAX_HOST_LEN: usize = 64;

/// The largest frames a receiver accepts (from the run's sizes).
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// f32 values in one transition batch (`ipc.batch_rows` x row length).
    pub max_batch_values: usize,
    /// f32 values of the actors' weights.
    pub n_params: usize,
}

/// One message between a gateway and the hub (a view into the bytes it was read from; the
/// Batch header is large, but a frame lives for one call only).
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Frame<'a> {
    /// Gateway -> hub, until answered: who it is and what it brings.
    Hello {
        host: &'a str,
        key: [u8; KEY_BYTES],
        fingerprint: u64,
        format_version: u32,
        gateway_pid: u32,
        /// Picked by the gateway; the answer repeats it.
        nonce: u64,
    },
    /// Hub -> gateway: admitted.
    Welcome {
        nonce: u64,
        /// Goes into every later frame between this gateway and the hub.
        host_token: u64,
        /// What the hub's broadcasts (weights, pings, shutdown) carry.
        run_token: u64,
        run_seed: u64,
    },
    /// Hub -> gateway: not admitted, and why (one line); `retry`: the cause may pass (the
    /// host name is held by a gateway the hub has not yet found dead).
    Refused {
        nonce: u64,
        retry: bool,
        reason: &'a str,
    },
    /// A control message of the run (Join, Leave, Heartbeat up; Accept, Refuse, Stop,
    /// Shutdown down), pids as the receiver's side knows them.
    Control {
        token: u64,
        msg: ControlMsg,
    },
    /// Gateway -> hub: one actor's batch, under the actor's own header.
    Batch {
        token: u64,
        header: TransitionHeader,
        /// `header.rows * header.row_len` f32, little-endian.
        rows: &'a [u8],
    },
    /// Hub -> gateway: the actor may send `batches` more.
    Credit {
        token: u64,
        actor_id: u32,
        batches: u32,
    },
    /// Gateway -> hub: an actor of the host died (its batches so far are all sent).
    Gone {
        token: u64,
        actor_id: u32,
        pid: u32,
    },
    /// Hub -> gateways: a weights version, once per host.
    Weights {
        token: u64,
        version: u64,
        explore: bool,
        /// `n_params` f32, little-endian.
        params: &'a [u8],
    },
    /// Either way: liveness; the answer echoes `sent_ns` (round-trip time).
    Ping {
        token: u64,
        sent_ns: u64,
    },
    Pong {
        token: u64,
        sent_ns: u64,
    },
    /// Gateway -> hub: leaving on purpose.
    Bye {
        token: u64,
    },
}

/// Why bytes from the network are not a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("{0} bytes: shorter than a frame's prefix")]
    Short(usize),
    #[error("not a uavnes frame (magic {0:02x?})")]
    Magic([u8; 4]),
    #[error("unknown frame kind {0}")]
    Kind(u8),
    #[error("{kind} frame: {got} bytes, expected {expected}")]
    Length {
        kind: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("{kind} frame of {values} values: more than the run allows ({max})")]
    TooLarge {
        kind: &'static str,
        values: usize,
        max: usize,
    },
    #[error("host name is not 1 to {MAX_HOST_LEN} bytes of UTF-8")]
    HostName,
    #[error("refusal text is not UTF-8")]
    Text,
}

const HELLO: u8 = 1;
const WELCOME: u8 = 2;
const REFUSED: u8 = 3;
const CONTROL: u8 = 4;
const BATCH: u8 = 5;
const CREDIT: u8 = 6;
const GONE: u8 = 7;
const WEIGHTS: u8 = 8;
const PING: u8 = 9;
const PONG: u8 = 10;
const BYE: u8 = 11;

const HEADER_BYTES: usize = size_of::<TransitionHeader>();
const CONTROL_BYTES: usize = size_of::<ControlMsg>();

/// The `#[repr(C)]` bytes of a plain-data header (integers and floats only).
fn pod_bytes<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: T is one of the wire's `#[repr(C)]` headers: integers and floats, no pointers;
    // reading its bytes (padding included, which the wire zero-fills via Default) is defined.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A plain-data header from exactly `size_of::<T>()` bytes.
fn pod_from<T: Copy + Default>(b: &[u8]) -> T {
    debug_assert_eq!(b.len(), size_of::<T>());
    let mut v = T::default();
    // SAFETY: T holds integers and floats only, so every bit pattern is a valid T; the lengths
    // match (checked by the callers).
    unsafe {
        std::ptr::copy_nonoverlapping(b.as_ptr(), (&raw mut v).cast::<u8>(), size_of::<T>());
    }
    v
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// f32 values to little-endian bytes, appended to `out`.
pub fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    out.reserve(values.len() * 4);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Value `i` of little-endian f32 bytes.
pub fn f32_at(bytes: &[u8], i: usize) -> f32 {
    f32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().expect("4 bytes"))
}

impl Frame<'_> {
    fn kind(&self) -> u8 {
        match self {
            Frame::Hello { .. } => HELLO,
            Frame::Welcome { .. } => WELCOME,
            Frame::Refused { .. } => REFUSED,
            Frame::Control { .. } => CONTROL,
            Frame::Batch { .. } => BATCH,
            Frame::Credit { .. } => CREDIT,
            Frame::Gone { .. } => GONE,
            Frame::Weights { .. } => WEIGHTS,
            Frame::Ping { .. } => PING,
            Frame::Pong { .. } => PONG,
            Frame::Bye { .. } => BYE,
        }
    }

    fn token(&self) -> u64 {
        match self {
            Frame::Hello { nonce, .. }
            | Frame::Welcome { nonce, .. }
            | Frame::Refused { nonce, .. } => *nonce,
            Frame::Control { token, .. }
            | Frame::Batch { token, .. }
            | Frame::Credit { token, .. }
            | Frame::Gone { token, .. }
            | Frame::Weights { token, .. }
            | Frame::Ping { token, .. }
            | Frame::Pong { token, .. }
            | Frame::Bye { token } => *token,
        }
    }

    /// Appends the frame's bytes to `out` (cleared first).
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&[self.kind(), 0, 0, 0]);
        out.extend_from_slice(&self.token().to_le_bytes());
        match self {
            Frame::Hello {
                host,
                key,
                fingerprint,
                format_version,
                gateway_pid,
                ..
            } => {
                out.extend_from_slice(key);
                out.extend_from_slice(&fingerprint.to_le_bytes());
                out.extend_from_slice(&format_version.to_le_bytes());
                out.extend_from_slice(&gateway_pid.to_le_bytes());
                out.extend_from_slice(host.as_bytes());
            }
            Frame::Welcome {
                host_token,
                run_token,
                run_seed,
                ..
            } => {
                out.extend_from_slice(&host_token.to_le_bytes());
                out.extend_from_slice(&run_token.to_le_bytes());
                out.extend_from_slice(&run_seed.to_le_bytes());
            }
            Frame::Refused { retry, reason, .. } => {
                out.push(u8::from(*retry));
                out.extend_from_slice(reason.as_bytes());
            }
            Frame::Control { msg, .. } => out.extend_from_slice(pod_bytes(msg)),
            Frame::Batch { header, rows, .. } => {
                out.extend_from_slice(pod_bytes(header));
                out.extend_from_slice(rows);
            }
            Frame::Credit {
                actor_id, batches, ..
            } => {
                out.extend_from_slice(&actor_id.to_le_bytes());
                out.extend_from_slice(&batches.to_le_bytes());
            }
            Frame::Gone { actor_id, pid, .. } => {
                out.extend_from_slice(&actor_id.to_le_bytes());
                out.extend_from_slice(&pid.to_le_bytes());
            }
            Frame::Weights {
                version,
                explore,
                params,
                ..
            } => {
                out.extend_from_slice(&version.to_le_bytes());
                out.extend_from_slice(&u64::from(*explore).to_le_bytes());
                out.extend_from_slice(params);
            }
            Frame::Ping { sent_ns, .. } | Frame::Pong { sent_ns, .. } => {
                out.extend_from_slice(&sent_ns.to_le_bytes());
            }
            Frame::Bye { .. } => {}
        }
    }

    /// Reads a frame from network bytes; never panics, never reads past `b`.
    pub fn decode<'a>(b: &'a [u8], limits: &Limits) -> Result<Frame<'a>, FrameError> {
        if b.len() < PREFIX {
            return Err(FrameError::Short(b.len()));
        }
        let magic: [u8; 4] = b[..4].try_into().expect("4 bytes");
        if magic != MAGIC {
            return Err(FrameError::Magic(magic));
        }
        let token = u64_at(b, 8);
        let body = &b[PREFIX..];
        let exact = |kind: &'static str, n: usize| {
            if body.len() == n {
                Ok(())
            } else {
                Err(FrameError::Length {
                    kind,
                    got: body.len(),
                    expected: n,
                })
            }
        };
        Ok(match b[4] {
            HELLO => {
                let fixed = KEY_BYTES + 16;
                if body.len() < fixed + 1 || body.len() > fixed + MAX_HOST_LEN {
                    return Err(FrameError::HostName);
                }
                let host = std::str::from_utf8(&body[fixed..]).map_err(|_| FrameError::HostName)?;
                Frame::Hello {
                    host,
                    key: body[..KEY_BYTES].try_into().expect("key bytes"),
                    fingerprint: u64_at(body, KEY_BYTES),
                    format_version: u32_at(body, KEY_BYTES + 8),
                    gateway_pid: u32_at(body, KEY_BYTES + 12),
                    nonce: token,
                }
            }
            WELCOME => {
                exact("Welcome", 24)?;
                Frame::Welcome {
                    nonce: token,
                    host_token: u64_at(body, 0),
                    run_token: u64_at(body, 8),
                    run_seed: u64_at(body, 16),
                }
            }
            REFUSED => {
                let Some((&retry, text)) = body.split_first() else {
                    return Err(FrameError::Text);
                };
                Frame::Refused {
                    nonce: token,
                    retry: retry != 0,
                    reason: std::str::from_utf8(text).map_err(|_| FrameError::Text)?,
                }
            }
            CONTROL => {
                exact("Control", CONTROL_BYTES)?;
                Frame::Control {
                    token,
                    msg: pod_from(body),
                }
            }
            BATCH => {
                if body.len() < HEADER_BYTES {
                    return Err(FrameError::Length {
                        kind: "Batch",
                        got: body.len(),
                        expected: HEADER_BYTES,
                    });
                }
                let header: TransitionHeader = pod_from(&body[..HEADER_BYTES]);
                let rows = &body[HEADER_BYTES..];
                let values = u64::from(header.rows) * u64::from(header.row_len);
                if values > limits.max_batch_values as u64 {
                    return Err(FrameError::TooLarge {
                        kind: "Batch",
                        values: values.min(usize::MAX as u64) as usize,
                        max: limits.max_batch_values,
                    });
                }
                if rows.len() as u64 != values * 4 {
                    return Err(FrameError::Length {
                        kind: "Batch",
                        got: body.len(),
                        expected: HEADER_BYTES + values as usize * 4,
                    });
                }
                Frame::Batch {
                    token,
                    header,
                    rows,
                }
            }
            CREDIT => {
                exact("Credit", 8)?;
                Frame::Credit {
                    token,
                    actor_id: u32_at(body, 0),
                    batches: u32_at(body, 4),
                }
            }
            GONE => {
                exact("Gone", 8)?;
                Frame::Gone {
                    token,
                    actor_id: u32_at(body, 0),
                    pid: u32_at(body, 4),
                }
            }
            WEIGHTS => {
                exact("Weights", 16 + limits.n_params * 4)?;
                Frame::Weights {
                    token,
                    version: u64_at(body, 0),
                    explore: u64_at(body, 8) != 0,
                    params: &body[16..],
                }
            }
            PING | PONG => {
                exact("Ping", 8)?;
                let sent_ns = u64_at(body, 0);
                if b[4] == PING {
                    Frame::Ping { token, sent_ns }
                } else {
                    Frame::Pong { token, sent_ns }
                }
            }
            BYE => {
                exact("Bye", 0)?;
                Frame::Bye { token }
            }
            k => return Err(FrameError::Kind(k)),
        })
    }
}

/// The format version a gateway's Hello must carry (that of the wire's headers).
pub const fn format_version() -> u32 {
    FORMAT_VERSION
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use uavnes_wire::Control;

    const LIMITS: Limits = Limits {
        max_batch_values: 64,
        n_params: 3,
    };

    fn round_trip(f: &Frame<'_>) {
        let mut b = Vec::new();
        f.encode(&mut b);
        assert_eq!(&Frame::decode(&b, &LIMITS).unwrap(), f);
    }

    #[test]
    fn every_kind_round_trips() {
        let mut header = TransitionHeader {
            rows: 2,
            row_len: 3,
            seq: 41,
            ..Default::default()
        };
        header.actor_id = 2;
        let mut rows = Vec::new();
        put_f32s(&mut rows, &[1.0, -2.5, 3.0, 0.0, 7.0, f32::MIN_POSITIVE]);
        let mut params = Vec::new();
        put_f32s(&mut params, &[0.5, 0.25, -1.0]);
        for f in [
            Frame::Hello {
                host: "rack-7",
                key: [9; KEY_BYTES],
                fingerprint: 0xdead_beef,
                format_version: 3,
                gateway_pid: 77,
                nonce: 5,
            },
            Frame::Welcome {
                nonce: 5,
                host_token: 6,
                run_token: 7,
                run_seed: 8,
            },
            Frame::Refused {
                nonce: 5,
                retry: true,
                reason: "wrong key",
            },
            Frame::Control {
                token: 1,
                msg: ControlMsg::from(Control::Stop { actor_id: 4 }),
            },
            Frame::Batch {
                token: 1,
                header,
                rows: &rows,
            },
            Frame::Credit {
                token: 1,
                actor_id: 2,
                batches: 3,
            },
            Frame::Gone {
                token: 1,
                actor_id: 2,
                pid: 99,
            },
            Frame::Weights {
                token: 2,
                version: 12,
                explore: true,
                params: &params,
            },
            Frame::Ping {
                token: 1,
                sent_ns: 123,
            },
            Frame::Pong {
                token: 1,
                sent_ns: 123,
            },
            Frame::Bye { token: 1 },
        ] {
            round_trip(&f);
        }
        assert_eq!(f32_at(&rows, 1), -2.5);
    }

    #[test]
    fn lengths_that_lie_are_refused() {
        let header = TransitionHeader {
            rows: 2,
            row_len: 3,
            ..Default::default()
        };
        let rows = vec![0u8; 5 * 4];
        let mut b = Vec::new();
        Frame::Batch {
            token: 1,
            header,
            rows: &rows,
        }
        .encode(&mut b);
        assert!(matches!(
            Frame::decode(&b, &LIMITS),
            Err(FrameError::Length { kind: "Batch", .. })
        ));
        let huge = TransitionHeader {
            rows: u32::MAX,
            row_len: u32::MAX,
            ..Default::default()
        };
        Frame::Batch {
            token: 1,
            header: huge,
            rows: &[],
        }
        .encode(&mut b);
        assert!(matches!(
            Frame::decode(&b, &LIMITS),
            Err(FrameError::TooLarge { .. })
        ));
        let params = vec![0u8; 4 * 4];
        Frame::Weights {
            token: 1,
            version: 1,
            explore: false,
            params: &params,
        }
        .encode(&mut b);
        assert!(matches!(
            Frame::decode(&b, &LIMITS),
            Err(FrameError::Length {
                kind: "Weights",
                ..
            })
        ));
        assert_eq!(
            Frame::decode(b"UVN2\x01\0\0\0\0\0\0\0\0\0\0\0", &LIMITS),
            Err(FrameError::Magic(*b"UVN2"))
        );
        assert_eq!(
            Frame::decode(b"UVN1\x63\0\0\0\0\0\0\0\0\0\0\0", &LIMITS),
            Err(FrameError::Kind(0x63))
        );
    }

    proptest! {
        /// Garbage never panics (it decodes or is refused).
        #[test]
        fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..400), kind in 0u8..14) {
            let _ = Frame::decode(&bytes, &LIMITS);
            let mut framed = bytes.clone();
            if framed.len() >= PREFIX {
                framed[..4].copy_from_slice(&MAGIC);
                framed[4] = kind;
                let _ = Frame::decode(&framed, &LIMITS);
            }
        }
    }
}
