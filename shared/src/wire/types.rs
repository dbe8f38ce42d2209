//! The `#[repr(C)]` wire types and their validation.
//!
//! Every type carries the wire [`FORMAT_VERSION`]; iceoryx2 additionally compares the
//! `#[type_name]`, size and alignment of each type when a service is opened, so a layout change
//! fails at open time (`IncompatibleTypes`) and a semantic change (same layout) fails here.
//! None of the types has implicit padding: every byte of a header is a named field.

use iceoryx2::prelude::ZeroCopySend;

/// Version of the wire format; bump it whenever the meaning of a field changes.
pub const FORMAT_VERSION: u32 = 1;

/// Most actors a run can have; the fixed size of the per-actor arrays in [`LearnerStats`].
pub const MAX_ACTORS: usize = 16;

/// Why a header or a message was not accepted. A rejected sample is dropped and counted; its
/// payload is never read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeaderError {
    #[error("wire format version {got}, expected {expected}")]
    FormatVersion { got: u32, expected: u32 },
    #[error("config fingerprint {got:016x}, expected {expected:016x}")]
    Fingerprint { got: u64, expected: u64 },
    #[error("actor id {got} out of range (at most {max} actors)")]
    ActorId { got: u32, max: usize },
    #[error("batch of actor {got} arrived on the service of actor {expected}")]
    WrongActor { got: u32, expected: u32 },
    #[error("row length {got}, expected {expected}")]
    RowLen { got: u32, expected: usize },
    #[error("{rows} rows x {row_len} values do not match a payload of {payload_len} values")]
    PayloadLen {
        rows: u32,
        row_len: u32,
        payload_len: usize,
    },
    #[error("header announces {n_params} parameters, payload holds {payload_len}")]
    ParamCount { n_params: u64, payload_len: usize },
    #[error("{got} parameters, expected {expected}")]
    ParamCountMismatch { got: u64, expected: usize },
    #[error("episode statistic {field} is not finite")]
    NonFinite { field: &'static str },
    #[error("unknown control message kind {0}")]
    UnknownKind(u32),
    #[error("unknown refuse reason {0}")]
    UnknownReason(u32),
    #[error("target of {got} actors exceeds the maximum of {max}")]
    TargetActors { got: u32, max: usize },
}

fn check_version(got: u32) -> Result<(), HeaderError> {
    if got == FORMAT_VERSION {
        Ok(())
    } else {
        Err(HeaderError::FormatVersion {
            got,
            expected: FORMAT_VERSION,
        })
    }
}

fn check_fingerprint(got: u64, expected: u64) -> Result<(), HeaderError> {
    if got == expected {
        Ok(())
    } else {
        Err(HeaderError::Fingerprint { got, expected })
    }
}

fn check_actor(got: u32) -> Result<(), HeaderError> {
    if (got as usize) < MAX_ACTORS {
        Ok(())
    } else {
        Err(HeaderError::ActorId {
            got,
            max: MAX_ACTORS,
        })
    }
}

/// Statistics of the episodes an actor finished since its previous batch: they travel with the
/// batch so the learner can log returns without a second channel.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    pub episodes_finished: u32,
    pub sum_return: f64,
    pub sum_coverage: f64,
    pub sum_uav_energy_j: f64,
    pub sum_system_energy_j: f64,
}

impl EpisodeStats {
    /// Adds one finished episode.
    pub fn add_episode(
        &mut self,
        ret: f64,
        coverage: f64,
        uav_energy_j: f64,
        system_energy_j: f64,
    ) {
        self.episodes_finished += 1;
        self.sum_return += ret;
        self.sum_coverage += coverage;
        self.sum_uav_energy_j += uav_energy_j;
        self.sum_system_energy_j += system_energy_j;
    }

    /// Adds another set of sums (e.g. on the learner side, over batches).
    pub fn merge(&mut self, other: &EpisodeStats) {
        self.episodes_finished += other.episodes_finished;
        self.sum_return += other.sum_return;
        self.sum_coverage += other.sum_coverage;
        self.sum_uav_energy_j += other.sum_uav_energy_j;
        self.sum_system_energy_j += other.sum_system_energy_j;
    }
}

/// User header of one transition batch (service `uavnes/<run>/transitions/<actor_id>`).
/// The payload is `rows * row_len` f32 values, one [`crate::RowLayout`] row after the other.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::TransitionHeader")]
pub struct TransitionHeader {
    pub format_version: u32,
    pub actor_id: u32,
    /// Per-publisher sequence number, 0, 1, 2, ... in send order; a hole is a lost batch.
    pub seq: u64,
    pub rows: u32,
    pub row_len: u32,
    /// Weights version the actor acted with.
    pub policy_version: u64,
    pub fingerprint: u64,
    /// CLOCK_MONOTONIC (ns) taken right before `send`; the learner subtracts it from its own
    /// clock when it copies the batch (batch age, including time spent waiting in `send`).
    pub send_time_ns: u64,
    pub episodes_finished: u32,
    /// Batches this publisher could not deliver before this one (saturating): lets the learner
    /// tell an actor-side discard from a loss in transport.
    pub discarded_before: u32,
    pub sum_return: f64,
    pub sum_coverage: f64,
    pub sum_uav_energy_j: f64,
    pub sum_system_energy_j: f64,
}

impl TransitionHeader {
    /// Checks everything the learner relies on before it reads the payload: format version,
    /// fingerprint, actor id range, row length, and `rows * row_len == payload_len` (so a
    /// malformed header can never lead to a read past the payload), and finite statistics.
    pub fn validate(
        &self,
        expected_fingerprint: u64,
        row_len: usize,
        payload_len: usize,
    ) -> Result<(), HeaderError> {
        check_version(self.format_version)?;
        check_fingerprint(self.fingerprint, expected_fingerprint)?;
        check_actor(self.actor_id)?;
        if self.row_len as usize != row_len {
            return Err(HeaderError::RowLen {
                got: self.row_len,
                expected: row_len,
            });
        }
        let values = u64::from(self.rows) * u64::from(self.row_len);
        if values != payload_len as u64 {
            return Err(HeaderError::PayloadLen {
                rows: self.rows,
                row_len: self.row_len,
                payload_len,
            });
        }
        for (field, v) in [
            ("sum_return", self.sum_return),
            ("sum_coverage", self.sum_coverage),
            ("sum_uav_energy_j", self.sum_uav_energy_j),
            ("sum_system_energy_j", self.sum_system_energy_j),
        ] {
            if !v.is_finite() {
                return Err(HeaderError::NonFinite { field });
            }
        }
        Ok(())
    }

    pub fn episode_stats(&self) -> EpisodeStats {
        EpisodeStats {
            episodes_finished: self.episodes_finished,
            sum_return: self.sum_return,
            sum_coverage: self.sum_coverage,
            sum_uav_energy_j: self.sum_uav_energy_j,
            sum_system_energy_j: self.sum_system_energy_j,
        }
    }

    pub(crate) fn set_episode_stats(&mut self, s: &EpisodeStats) {
        self.episodes_finished = s.episodes_finished;
        self.sum_return = s.sum_return;
        self.sum_coverage = s.sum_coverage;
        self.sum_uav_energy_j = s.sum_uav_energy_j;
        self.sum_system_energy_j = s.sum_system_energy_j;
    }
}

/// User header of the flat actor weights (service `uavnes/<run>/weights`).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::WeightsHeader")]
pub struct WeightsHeader {
    pub format_version: u32,
    /// Process id of the publishing learner (for `inspect` and logs).
    pub learner_pid: u32,
    pub fingerprint: u64,
    /// 1, 2, 3, ...: the policy version actors report back in their batches.
    pub version: u64,
    pub n_params: u64,
}

impl WeightsHeader {
    /// Format version, fingerprint, `n_params == payload_len`, and `n_params` equal to the
    /// expected count when one is given.
    pub fn validate(
        &self,
        expected_fingerprint: u64,
        expected_n_params: Option<usize>,
        payload_len: usize,
    ) -> Result<(), HeaderError> {
        check_version(self.format_version)?;
        check_fingerprint(self.fingerprint, expected_fingerprint)?;
        if self.n_params != payload_len as u64 {
            return Err(HeaderError::ParamCount {
                n_params: self.n_params,
                payload_len,
            });
        }
        if let Some(n) = expected_n_params
            && self.n_params != n as u64
        {
            return Err(HeaderError::ParamCountMismatch {
                got: self.n_params,
                expected: n,
            });
        }
        Ok(())
    }
}

/// Why the learner refused an actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RefuseReason {
    FingerprintMismatch = 1,
    IdTaken = 2,
    IdOutOfRange = 3,
    FormatVersion = 4,
    ShuttingDown = 5,
}

impl RefuseReason {
    pub fn from_u32(v: u32) -> Result<RefuseReason, HeaderError> {
        Ok(match v {
            1 => RefuseReason::FingerprintMismatch,
            2 => RefuseReason::IdTaken,
            3 => RefuseReason::IdOutOfRange,
            4 => RefuseReason::FormatVersion,
            5 => RefuseReason::ShuttingDown,
            v => return Err(HeaderError::UnknownReason(v)),
        })
    }
}

impl core::fmt::Display for RefuseReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            RefuseReason::FingerprintMismatch => "config fingerprint differs from the learner's",
            RefuseReason::IdTaken => "actor id already taken",
            RefuseReason::IdOutOfRange => "actor id out of range",
            RefuseReason::FormatVersion => "wire format version differs",
            RefuseReason::ShuttingDown => "learner is shutting down",
        })
    }
}

/// Kind codes of [`ControlMsg::kind`].
pub mod kind {
    pub const JOIN: u32 = 1;
    pub const LEAVE: u32 = 2;
    pub const HEARTBEAT: u32 = 3;
    pub const SCALE: u32 = 4;
    pub const SHUTDOWN: u32 = 5;
    pub const ACCEPT: u32 = 6;
    pub const REFUSE: u32 = 7;
}

/// One control message as it travels: a kind code plus fixed fields whose meaning depends on
/// the kind. Build it from a [`Control`] and read it back with [`ControlMsg::decode`].
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::ControlMsg")]
pub struct ControlMsg {
    pub format_version: u32,
    pub kind: u32,
    pub actor_id: u32,
    pub pid: u32,
    /// Join: the actor's config fingerprint.
    pub fingerprint: u64,
    /// Heartbeat: policy version; Scale: target actors; Refuse: reason code.
    pub a: u64,
    /// Heartbeat: environment steps so far.
    pub b: u64,
    /// CLOCK_MONOTONIC (ns) at encoding.
    pub time_ns: u64,
}

/// The decoded control messages. Actor -> learner: `Join`, `Leave`, `Heartbeat`; `uavnes
/// scale` -> learner: `Scale`; learner -> actors: `Accept`, `Refuse`, `Shutdown`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Join {
        actor_id: u32,
        fingerprint: u64,
        pid: u32,
    },
    Leave {
        actor_id: u32,
        pid: u32,
    },
    Heartbeat {
        actor_id: u32,
        pid: u32,
        policy_version: u64,
        env_steps: u64,
    },
    Scale {
        target_actors: u32,
    },
    Shutdown,
    Accept {
        actor_id: u32,
        pid: u32,
    },
    Refuse {
        actor_id: u32,
        pid: u32,
        reason: RefuseReason,
    },
}

impl From<Control> for ControlMsg {
    fn from(c: Control) -> ControlMsg {
        let mut m = ControlMsg {
            format_version: FORMAT_VERSION,
            time_ns: super::time::monotonic_ns(),
            ..ControlMsg::default()
        };
        match c {
            Control::Join {
                actor_id,
                fingerprint,
                pid,
            } => {
                m.kind = kind::JOIN;
                m.actor_id = actor_id;
                m.fingerprint = fingerprint;
                m.pid = pid;
            }
            Control::Leave { actor_id, pid } => {
                m.kind = kind::LEAVE;
                m.actor_id = actor_id;
                m.pid = pid;
            }
            Control::Heartbeat {
                actor_id,
                pid,
                policy_version,
                env_steps,
            } => {
                m.kind = kind::HEARTBEAT;
                m.actor_id = actor_id;
                m.pid = pid;
                m.a = policy_version;
                m.b = env_steps;
            }
            Control::Scale { target_actors } => {
                m.kind = kind::SCALE;
                m.a = u64::from(target_actors);
            }
            Control::Shutdown => m.kind = kind::SHUTDOWN,
            Control::Accept { actor_id, pid } => {
                m.kind = kind::ACCEPT;
                m.actor_id = actor_id;
                m.pid = pid;
            }
            Control::Refuse {
                actor_id,
                pid,
                reason,
            } => {
                m.kind = kind::REFUSE;
                m.actor_id = actor_id;
                m.pid = pid;
                m.a = reason as u64;
            }
        }
        m
    }
}

impl ControlMsg {
    /// Checks the format version, the kind and the ranges of its fields (actor ids below
    /// [`MAX_ACTORS`], except in Join and Refuse). A Join's fingerprint and id are returned as
    /// sent: checking them against its config (`max_actors`) is the learner's decision, answered
    /// with `Refuse { reason: FingerprintMismatch | IdOutOfRange | IdTaken }`.
    pub fn decode(&self) -> Result<Control, HeaderError> {
        check_version(self.format_version)?;
        let c = match self.kind {
            kind::JOIN => {
                // No range check: the learner answers an out-of-range id with
                // `Refuse { reason: IdOutOfRange }`, which needs the id and pid.
                return Ok(Control::Join {
                    actor_id: self.actor_id,
                    fingerprint: self.fingerprint,
                    pid: self.pid,
                });
            }
            kind::LEAVE => Control::Leave {
                actor_id: self.actor_id,
                pid: self.pid,
            },
            kind::HEARTBEAT => Control::Heartbeat {
                actor_id: self.actor_id,
                pid: self.pid,
                policy_version: self.a,
                env_steps: self.b,
            },
            kind::SCALE => {
                if self.a > MAX_ACTORS as u64 {
                    return Err(HeaderError::TargetActors {
                        got: self.a.min(u64::from(u32::MAX)) as u32,
                        max: MAX_ACTORS,
                    });
                }
                return Ok(Control::Scale {
                    target_actors: self.a as u32,
                });
            }
            kind::SHUTDOWN => return Ok(Control::Shutdown),
            kind::ACCEPT => Control::Accept {
                actor_id: self.actor_id,
                pid: self.pid,
            },
            kind::REFUSE => {
                let reason = u32::try_from(self.a)
                    .map_err(|_| HeaderError::UnknownReason(u32::MAX))
                    .and_then(RefuseReason::from_u32)?;
                // An out-of-range id is exactly what a Refuse may be about: no range check.
                return Ok(Control::Refuse {
                    actor_id: self.actor_id,
                    pid: self.pid,
                    reason,
                });
            }
            k => return Err(HeaderError::UnknownKind(k)),
        };
        check_actor(self.actor_id)?;
        Ok(c)
    }
}

/// The learner's live counters, published periodically on `uavnes/<run>/stats` (history 1, so
/// `uavnes inspect` gets the newest at once). Per-actor arrays are indexed by actor id.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::LearnerStats")]
pub struct LearnerStats {
    pub format_version: u32,
    pub actors_connected: u32,
    pub fingerprint: u64,
    /// CLOCK_MONOTONIC (ns) when published.
    pub time_ns: u64,
    pub learner_updates: u64,
    pub weights_version: u64,
    pub rows_received: u64,
    pub rows_dropped: u64,
    pub batches_rejected: u64,
    pub replay_size: u64,
    /// Measured sampled rows per inserted row.
    pub samples_per_insert: f64,
    pub rate_limiter_blocked_ns: u64,
    pub actor_rows: [u64; MAX_ACTORS],
    pub actor_batches: [u64; MAX_ACTORS],
    pub actor_seq_gaps: [u64; MAX_ACTORS],
    pub actor_drops: [u64; MAX_ACTORS],
    pub actor_policy_version: [u64; MAX_ACTORS],
    /// Worst batch age (ns, send -> copy) seen per actor since the previous publication.
    pub actor_worst_latency_ns: [u64; MAX_ACTORS],
}

impl LearnerStats {
    pub fn validate(&self, expected_fingerprint: u64) -> Result<(), HeaderError> {
        check_version(self.format_version)?;
        check_fingerprint(self.fingerprint, expected_fingerprint)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> TransitionHeader {
        TransitionHeader {
            format_version: FORMAT_VERSION,
            actor_id: 3,
            rows: 4,
            row_len: 10,
            fingerprint: 0xabc,
            ..Default::default()
        }
    }

    #[test]
    fn no_implicit_padding() {
        assert_eq!(core::mem::size_of::<TransitionHeader>(), 88);
        assert_eq!(core::mem::size_of::<WeightsHeader>(), 32);
        assert_eq!(core::mem::size_of::<ControlMsg>(), 48);
        assert_eq!(
            core::mem::size_of::<LearnerStats>(),
            88 + 6 * 8 * MAX_ACTORS
        );
    }

    #[test]
    fn transition_header_checks() {
        assert_eq!(header().validate(0xabc, 10, 40), Ok(()));
        assert!(matches!(
            header().validate(0xabd, 10, 40),
            Err(HeaderError::Fingerprint { .. })
        ));
        assert!(matches!(
            header().validate(0xabc, 10, 39),
            Err(HeaderError::PayloadLen { .. })
        ));
        assert!(matches!(
            header().validate(0xabc, 11, 44),
            Err(HeaderError::RowLen { .. })
        ));
        let mut h = header();
        h.actor_id = MAX_ACTORS as u32;
        assert!(matches!(
            h.validate(0xabc, 10, 40),
            Err(HeaderError::ActorId { .. })
        ));
        let mut h = header();
        h.format_version = 0;
        assert!(matches!(
            h.validate(0xabc, 10, 40),
            Err(HeaderError::FormatVersion { .. })
        ));
        let mut h = header();
        h.rows = u32::MAX;
        h.row_len = u32::MAX;
        assert!(h.validate(0xabc, u32::MAX as usize, 0).is_err());
        let mut h = header();
        h.sum_return = f64::NAN;
        assert!(matches!(
            h.validate(0xabc, 10, 40),
            Err(HeaderError::NonFinite { .. })
        ));
    }

    #[test]
    fn control_round_trip() {
        let all = [
            Control::Join {
                actor_id: 2,
                fingerprint: 7,
                pid: 99,
            },
            Control::Leave {
                actor_id: 2,
                pid: 99,
            },
            Control::Heartbeat {
                actor_id: 15,
                pid: 1,
                policy_version: 4,
                env_steps: 1000,
            },
            Control::Scale { target_actors: 16 },
            Control::Shutdown,
            Control::Accept {
                actor_id: 0,
                pid: 5,
            },
            Control::Refuse {
                actor_id: 40,
                pid: 5,
                reason: RefuseReason::IdOutOfRange,
            },
        ];
        for c in all {
            assert_eq!(ControlMsg::from(c).decode(), Ok(c));
        }
        let mut m = ControlMsg::from(Control::Shutdown);
        m.kind = 99;
        assert_eq!(m.decode(), Err(HeaderError::UnknownKind(99)));
        let mut m = ControlMsg::from(Control::Leave {
            actor_id: 1,
            pid: 1,
        });
        m.actor_id = 16;
        assert!(matches!(m.decode(), Err(HeaderError::ActorId { .. })));
        let m = ControlMsg::from(Control::Scale { target_actors: 17 });
        assert!(matches!(m.decode(), Err(HeaderError::TargetActors { .. })));
    }
}
