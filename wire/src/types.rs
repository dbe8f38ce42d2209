//! The `#[repr(C)]` wire types and their validation.
//!
//! Every type carries the wire [`FORMAT_VERSION`]; iceoryx2 additionally compares the
//! `#[type_name]`, size and alignment of each type when a service is opened, so a layout change
//! fails at open time (`IncompatibleTypes`) and a semantic change (same layout) fails here.
//! None of the types has implicit padding: every byte of a header is a named field.

use iceoryx2::prelude::ZeroCopySend;
use uavnes_shared::episode::EpisodeStats;

/// Version of the wire format; bump it whenever the meaning of a field changes.
pub const FORMAT_VERSION: u32 = 2;

/// Most actors a run can have; the fixed size of the per-actor arrays in [`LearnerStats`].
pub const MAX_ACTORS: usize = uavnes_shared::config::MAX_ACTORS as usize;

/// Episode records one transition batch carries at most. Episodes that finish faster than the
/// batches leave wait in the actor and ride on the next batches (an actor finishes about
/// `batch_rows / episode.steps` episodes per batch, 2.56 with the defaults).
pub const MAX_EPISODES_PER_BATCH: usize = 8;

/// `Join` with this actor id asks the learner to assign a free id (answered with an `Accept`
/// that carries it; the actor then creates its publisher and joins with that id).
pub const ANY_ACTOR: u32 = u32::MAX;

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
    #[error("actor generation {0} out of range")]
    Generation(u64),
    #[error("unknown refuse reason {0}")]
    UnknownReason(u32),
    #[error("target of {got} actors exceeds the maximum of {max}")]
    TargetActors { got: u32, max: usize },
    #[error("{got} episode records in one batch (at most {max})")]
    EpisodeCount { got: u32, max: usize },
}

/// A rejected batch's cause, for the per-cause counters of [`LearnerStats`] and `inspect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum RejectCause {
    FormatVersion,
    Fingerprint,
    ActorId,
    RowLen,
    PayloadLen,
    Episodes,
    Other,
}

impl RejectCause {
    pub const ALL: [RejectCause; REJECT_CAUSES] = [
        RejectCause::FormatVersion,
        RejectCause::Fingerprint,
        RejectCause::ActorId,
        RejectCause::RowLen,
        RejectCause::PayloadLen,
        RejectCause::Episodes,
        RejectCause::Other,
    ];

    pub fn name(self) -> &'static str {
        match self {
            RejectCause::FormatVersion => "format_version",
            RejectCause::Fingerprint => "fingerprint",
            RejectCause::ActorId => "actor_id",
            RejectCause::RowLen => "row_len",
            RejectCause::PayloadLen => "payload_len",
            RejectCause::Episodes => "episodes",
            RejectCause::Other => "other",
        }
    }
}

/// Number of [`RejectCause`]s.
pub const REJECT_CAUSES: usize = 7;

impl HeaderError {
    pub fn cause(&self) -> RejectCause {
        match self {
            HeaderError::FormatVersion { .. } => RejectCause::FormatVersion,
            HeaderError::Fingerprint { .. } => RejectCause::Fingerprint,
            HeaderError::ActorId { .. } | HeaderError::WrongActor { .. } => RejectCause::ActorId,
            HeaderError::RowLen { .. } => RejectCause::RowLen,
            HeaderError::PayloadLen { .. } => RejectCause::PayloadLen,
            HeaderError::NonFinite { .. } | HeaderError::EpisodeCount { .. } => {
                RejectCause::Episodes
            }
            _ => RejectCause::Other,
        }
    }
}

/// What the learner expects of every batch on one actor's `transitions/<id>` service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchExpectation {
    pub fingerprint: u64,
    pub row_len: usize,
    pub actor_id: u32,
}

/// The learner's one admission check of a transition batch, before any payload value is read:
/// `Ok(rows)` exactly when the header belongs to this run, this actor and this row layout, and
/// `rows x row_len` is the payload's length, so `rows` rows can be read from it and no more.
pub fn validate_batch(
    header: &TransitionHeader,
    expect: &BatchExpectation,
    payload_len: usize,
) -> Result<usize, HeaderError> {
    header.validate(expect.fingerprint, expect.row_len, payload_len)?;
    if header.actor_id != expect.actor_id {
        return Err(HeaderError::WrongActor {
            got: header.actor_id,
            expected: expect.actor_id,
        });
    }
    Ok(header.rows as usize)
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

/// One finished training episode, as it travels in a [`TransitionHeader`]: the `#[repr(C)]`
/// form of [`EpisodeStats`], field for field (coverage 0 and no step with sleeping-cell users
/// where the statistics say NaN), so the learner logs one `metrics.csv` row per episode
/// exactly as in process.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::EpisodeRecord")]
pub struct EpisodeRecord {
    /// Mean over steps of the mean UAV reward.
    pub reward_per_step: f64,
    /// Mean coverage over the steps with sleeping-cell users; 0 when there were none (then
    /// `steps_with_sleeping_users` is 0 and [`EpisodeRecord::coverage`] is `None`).
    pub coverage: f64,
    pub uav_energy_j: f64,
    pub system_energy_j: f64,
    pub all_on_energy_j: f64,
    pub steps_with_sleeping_users: u32,
    pub reserved: u32,
}

impl EpisodeRecord {
    /// `None` when no step of the episode had sleeping-cell users (coverage undefined).
    pub fn coverage(&self) -> Option<f64> {
        (self.steps_with_sleeping_users > 0).then_some(self.coverage)
    }

    fn check(&self) -> Result<(), HeaderError> {
        for (field, v) in [
            ("reward_per_step", self.reward_per_step),
            ("coverage", self.coverage),
            ("uav_energy_j", self.uav_energy_j),
            ("system_energy_j", self.system_energy_j),
            ("all_on_energy_j", self.all_on_energy_j),
        ] {
            if !v.is_finite() {
                return Err(HeaderError::NonFinite { field });
            }
        }
        Ok(())
    }
}

impl From<&EpisodeStats> for EpisodeRecord {
    fn from(e: &EpisodeStats) -> EpisodeRecord {
        let has_cov = e.steps_with_sleeping_users > 0 && e.coverage.is_finite();
        EpisodeRecord {
            reward_per_step: e.reward_per_step,
            coverage: if has_cov { e.coverage } else { 0.0 },
            uav_energy_j: e.uav_energy_j,
            system_energy_j: e.system_energy_j,
            all_on_energy_j: e.all_on_energy_j,
            steps_with_sleeping_users: if has_cov {
                e.steps_with_sleeping_users
            } else {
                0
            },
            reserved: 0,
        }
    }
}

impl From<&EpisodeRecord> for EpisodeStats {
    /// Coverage NaN when undefined, as the statistics have it.
    fn from(r: &EpisodeRecord) -> EpisodeStats {
        EpisodeStats {
            coverage: r.coverage().unwrap_or(f64::NAN),
            reward_per_step: r.reward_per_step,
            uav_energy_j: r.uav_energy_j,
            system_energy_j: r.system_energy_j,
            all_on_energy_j: r.all_on_energy_j,
            steps_with_sleeping_users: r.steps_with_sleeping_users,
        }
    }
}

/// Sums over the episodes of many batches (the learner's per-actor counters).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct EpisodeTotals {
    pub episodes_finished: u32,
    /// Sum of [`EpisodeRecord::reward_per_step`].
    pub sum_reward_per_step: f64,
    /// Sum of the defined coverages, over `episodes_with_coverage` episodes.
    pub sum_coverage: f64,
    pub episodes_with_coverage: u32,
    pub sum_uav_energy_j: f64,
    pub sum_system_energy_j: f64,
}

impl EpisodeTotals {
    /// Adds one finished episode.
    pub fn add(&mut self, e: &EpisodeRecord) {
        self.episodes_finished += 1;
        self.sum_reward_per_step += e.reward_per_step;
        if let Some(c) = e.coverage() {
            self.sum_coverage += c;
            self.episodes_with_coverage += 1;
        }
        self.sum_uav_energy_j += e.uav_energy_j;
        self.sum_system_energy_j += e.system_energy_j;
    }

    /// Adds another set of sums.
    pub fn merge(&mut self, other: &EpisodeTotals) {
        self.episodes_finished += other.episodes_finished;
        self.sum_reward_per_step += other.sum_reward_per_step;
        self.sum_coverage += other.sum_coverage;
        self.episodes_with_coverage += other.episodes_with_coverage;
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
    /// Valid entries of `episodes` (at most [`MAX_EPISODES_PER_BATCH`]).
    pub episodes_finished: u32,
    /// Batches this publisher could not deliver before this one (saturating): lets the learner
    /// tell an actor-side discard from a loss in transport.
    pub discarded_before: u32,
    /// Episodes that finished since the previous delivered batch (the first `episodes_finished`).
    pub episodes: [EpisodeRecord; MAX_EPISODES_PER_BATCH],
}

impl TransitionHeader {
    /// Checks everything the learner relies on before it reads the payload: format version,
    /// fingerprint, actor id range, row length, and `rows * row_len == payload_len` (so a
    /// malformed header can never lead to a read past the payload), the episode count and
    /// finite episode figures.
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
        if self.episodes_finished as usize > MAX_EPISODES_PER_BATCH {
            return Err(HeaderError::EpisodeCount {
                got: self.episodes_finished,
                max: MAX_EPISODES_PER_BATCH,
            });
        }
        self.episode_records()
            .iter()
            .try_for_each(EpisodeRecord::check)
    }

    /// The episodes that finished with this batch (call after [`Self::validate`]; an
    /// out-of-range count is clamped).
    pub fn episode_records(&self) -> &[EpisodeRecord] {
        let n = (self.episodes_finished as usize).min(MAX_EPISODES_PER_BATCH);
        &self.episodes[..n]
    }

    /// Sums of [`Self::episode_records`].
    pub fn episode_totals(&self) -> EpisodeTotals {
        let mut s = EpisodeTotals::default();
        for e in self.episode_records() {
            s.add(e);
        }
        s
    }

    /// Copies up to [`MAX_EPISODES_PER_BATCH`] records in; returns how many it took.
    pub(crate) fn set_episodes(&mut self, episodes: &[EpisodeRecord]) -> usize {
        let n = episodes.len().min(MAX_EPISODES_PER_BATCH);
        self.episodes[..n].copy_from_slice(&episodes[..n]);
        self.episodes_finished = n as u32;
        n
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
    /// 1: actors add exploration noise; 0: they act deterministically (the learner turns it
    /// off after `noise.off_after_episode` episodes). Travels with the weights so an actor never
    /// acts with one policy version and another version's exploration setting.
    pub explore: u32,
    pub reserved: u32,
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
    NoFreeId = 6,
}

impl RefuseReason {
    pub fn from_u32(v: u32) -> Result<RefuseReason, HeaderError> {
        Ok(match v {
            1 => RefuseReason::FingerprintMismatch,
            2 => RefuseReason::IdTaken,
            3 => RefuseReason::IdOutOfRange,
            4 => RefuseReason::FormatVersion,
            5 => RefuseReason::ShuttingDown,
            6 => RefuseReason::NoFreeId,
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
            RefuseReason::NoFreeId => "no free actor id (ipc.max_actors actors are running)",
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
    pub const STOP: u32 = 8;
    pub const SCALE_ANSWER: u32 = 9;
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
    /// Join: the actor's config fingerprint; Refuse: the learner's.
    pub fingerprint: u64,
    /// Heartbeat: policy version; Leave: batches delivered; Scale, ScaleAnswer: target actors;
    /// Accept: run seed; Refuse: reason code.
    pub a: u64,
    /// Heartbeat: environment steps so far; Leave: rows delivered; ScaleAnswer: 1 if accepted.
    pub b: u64,
    /// Heartbeat: batches delivered so far; Leave: rows the actor could not deliver.
    pub c: u64,
    /// CLOCK_MONOTONIC (ns) at encoding.
    pub time_ns: u64,
}

/// The decoded control messages. Actor -> learner: `Join`, `Leave`, `Heartbeat`; `uavnes
/// scale` -> learner: `Scale`, answered with `ScaleAnswer`; learner -> actors: `Accept`,
/// `Refuse`, `Shutdown` (all) and `Stop` (one actor).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// `actor_id` [`ANY_ACTOR`]: assign me a free id.
    Join {
        actor_id: u32,
        fingerprint: u64,
        pid: u32,
    },
    /// A clean exit, with the actor's own count of what it delivered, so the learner can
    /// account for every row (delivered = received + still buffered at the end).
    Leave {
        actor_id: u32,
        pid: u32,
        batches_delivered: u64,
        rows_delivered: u64,
        rows_undelivered: u64,
    },
    Heartbeat {
        actor_id: u32,
        pid: u32,
        policy_version: u64,
        env_steps: u64,
        batches_delivered: u64,
    },
    /// `pid`: the requesting process, which the answer is addressed to. `host` 0: the learner's
    /// own actors; `h` > 0: the actors of the gateway the network hub numbers `h - 1`
    /// ([`HostRecord::index`]), which the learner passes on to its hub.
    Scale {
        target_actors: u32,
        pid: u32,
        host: u32,
    },
    /// The learner took a `Scale` of `pid`: it now heads for `target_actors` (the request capped
    /// at `ipc.max_actors`), or declined (`accepted` false: it spawns no actors, or shared
    /// memory is short; its own output says which). The requester keeps its publisher until
    /// this arrives: iceoryx2 drops samples of a publisher that left before they were read.
    ScaleAnswer {
        pid: u32,
        target_actors: u32,
        accepted: bool,
    },
    Shutdown,
    /// Ask one actor to leave (scaling down).
    Stop {
        actor_id: u32,
    },
    /// The join is accepted (or, for an [`ANY_ACTOR`] join, `actor_id` is reserved for `pid`).
    /// `run_seed`: the learner's run seed, from which the actor's random streams derive;
    /// `generation`: the processes of this id before this one (spawned or started by hand), so
    /// that a replacement never replays its predecessor's streams (0 for a reservation).
    Accept {
        actor_id: u32,
        pid: u32,
        run_seed: u64,
        generation: u32,
    },
    Refuse {
        actor_id: u32,
        pid: u32,
        reason: RefuseReason,
        /// The learner's config fingerprint (so the actor can name both in its error).
        learner_fingerprint: u64,
    },
}

impl Control {
    /// The message with its process id replaced (messages without one are returned as they
    /// are): how the network hub gives a remote actor's messages the pid the learner knows it
    /// by, and its answers back the actor's own.
    pub fn with_pid(mut self, new: u32) -> Control {
        match &mut self {
            Control::Join { pid, .. }
            | Control::Leave { pid, .. }
            | Control::Heartbeat { pid, .. }
            | Control::Scale { pid, .. }
            | Control::ScaleAnswer { pid, .. }
            | Control::Accept { pid, .. }
            | Control::Refuse { pid, .. } => *pid = new,
            Control::Shutdown | Control::Stop { .. } => {}
        }
        self
    }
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
            Control::Leave {
                actor_id,
                pid,
                batches_delivered,
                rows_delivered,
                rows_undelivered,
            } => {
                m.kind = kind::LEAVE;
                m.actor_id = actor_id;
                m.pid = pid;
                m.a = batches_delivered;
                m.b = rows_delivered;
                m.c = rows_undelivered;
            }
            Control::Heartbeat {
                actor_id,
                pid,
                policy_version,
                env_steps,
                batches_delivered,
            } => {
                m.kind = kind::HEARTBEAT;
                m.actor_id = actor_id;
                m.pid = pid;
                m.a = policy_version;
                m.b = env_steps;
                m.c = batches_delivered;
            }
            Control::Scale {
                target_actors,
                pid,
                host,
            } => {
                m.kind = kind::SCALE;
                m.pid = pid;
                m.a = u64::from(target_actors);
                m.actor_id = host;
            }
            Control::ScaleAnswer {
                pid,
                target_actors,
                accepted,
            } => {
                m.kind = kind::SCALE_ANSWER;
                m.pid = pid;
                m.a = u64::from(target_actors);
                m.b = u64::from(accepted);
            }
            Control::Shutdown => m.kind = kind::SHUTDOWN,
            Control::Stop { actor_id } => {
                m.kind = kind::STOP;
                m.actor_id = actor_id;
            }
            Control::Accept {
                actor_id,
                pid,
                run_seed,
                generation,
            } => {
                m.kind = kind::ACCEPT;
                m.actor_id = actor_id;
                m.pid = pid;
                m.a = run_seed;
                m.b = u64::from(generation);
            }
            Control::Refuse {
                actor_id,
                pid,
                reason,
                learner_fingerprint,
            } => {
                m.kind = kind::REFUSE;
                m.actor_id = actor_id;
                m.pid = pid;
                m.a = reason as u64;
                m.fingerprint = learner_fingerprint;
            }
        }
        m
    }
}

impl ControlMsg {
    /// `a` as the actor count of a Scale or ScaleAnswer, at most [`MAX_ACTORS`].
    fn target_actors(&self) -> Result<u32, HeaderError> {
        if self.a > MAX_ACTORS as u64 {
            return Err(HeaderError::TargetActors {
                got: self.a.min(u64::from(u32::MAX)) as u32,
                max: MAX_ACTORS,
            });
        }
        Ok(self.a as u32)
    }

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
                batches_delivered: self.a,
                rows_delivered: self.b,
                rows_undelivered: self.c,
            },
            kind::HEARTBEAT => Control::Heartbeat {
                actor_id: self.actor_id,
                pid: self.pid,
                policy_version: self.a,
                env_steps: self.b,
                batches_delivered: self.c,
            },
            kind::SCALE => {
                return Ok(Control::Scale {
                    target_actors: self.target_actors()?,
                    pid: self.pid,
                    host: self.actor_id,
                });
            }
            kind::SCALE_ANSWER => {
                return Ok(Control::ScaleAnswer {
                    pid: self.pid,
                    target_actors: self.target_actors()?,
                    accepted: self.b != 0,
                });
            }
            kind::SHUTDOWN => return Ok(Control::Shutdown),
            kind::STOP => Control::Stop {
                actor_id: self.actor_id,
            },
            kind::ACCEPT => Control::Accept {
                actor_id: self.actor_id,
                pid: self.pid,
                run_seed: self.a,
                generation: u32::try_from(self.b).map_err(|_| HeaderError::Generation(self.b))?,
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
                    learner_fingerprint: self.fingerprint,
                });
            }
            k => return Err(HeaderError::UnknownKind(k)),
        };
        check_actor(self.actor_id)?;
        Ok(c)
    }
}

/// The learner's live counters, published periodically on `uavnes/<run>/stats` (history 1, so
/// `uavnes inspect` gets the newest at once). Per-actor arrays are indexed by actor id; rates
/// are left to the reader (differences of two snapshots over `time_ns`).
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
    /// `batches_rejected` by [`RejectCause`] (indexed by `cause as usize`).
    pub batches_rejected_by_cause: [u64; REJECT_CAUSES],
    /// Rows with a NaN or infinite value, dropped at ingest.
    pub rows_nonfinite: u64,
    /// Updates refused for a non-finite loss, priority or parameter.
    pub updates_refused: u64,
    pub replay_size: u64,
    /// Measured sampled rows per inserted row.
    pub samples_per_insert: f64,
    /// Time the rate limiter held inserts back (actors blocked), ns.
    pub rate_limiter_blocked_ns: u64,
    pub learner_pid: u32,
    /// f32 values per row (MB/s = rows/s x row_len x 4).
    pub row_len: u32,
    pub episodes: u64,
    /// Time the learner waited for rows because it could not sample yet, ns.
    pub sample_blocked_ns: u64,
    pub replay_capacity: u64,
    /// Shared memory the run's services map, by the wire layer's estimate, bytes.
    pub shm_estimate_bytes: u64,
    /// Bit i: actor i is connected.
    pub actor_connected_mask: u32,
    pub target_actors: u32,
    pub actor_rows: [u64; MAX_ACTORS],
    pub actor_batches: [u64; MAX_ACTORS],
    pub actor_seq_gaps: [u64; MAX_ACTORS],
    /// Batches the actor could not deliver (its own count, from the batch headers).
    pub actor_drops: [u64; MAX_ACTORS],
    pub actor_policy_version: [u64; MAX_ACTORS],
    /// Worst batch age (ns, send -> copy) seen per actor since the previous publication.
    pub actor_worst_latency_ns: [u64; MAX_ACTORS],
    /// Batches the actor reports delivered (heartbeat): minus `actor_batches`, the batches
    /// in flight.
    pub actor_batches_sent: [u64; MAX_ACTORS],
    pub actor_env_steps: [u64; MAX_ACTORS],
    pub actor_pid: [u32; MAX_ACTORS],
    /// Times the learner restarted a spawned actor of this id after it died.
    pub actor_respawns: [u32; MAX_ACTORS],
}

impl LearnerStats {
    pub fn validate(&self, expected_fingerprint: u64) -> Result<(), HeaderError> {
        check_version(self.format_version)?;
        check_fingerprint(self.fingerprint, expected_fingerprint)
    }

    pub fn is_connected(&self, actor: usize) -> bool {
        actor < MAX_ACTORS && self.actor_connected_mask & (1 << actor) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_records_round_trip() {
        let e = EpisodeStats {
            coverage: 0.75,
            reward_per_step: -0.5,
            uav_energy_j: 10.0,
            system_energy_j: 1000.0,
            all_on_energy_j: 1200.0,
            steps_with_sleeping_users: 30,
        };
        let back = EpisodeStats::from(&EpisodeRecord::from(&e));
        assert_eq!(format!("{back:?}"), format!("{e:?}"));
        let none = EpisodeStats {
            coverage: f64::NAN,
            steps_with_sleeping_users: 0,
            ..e
        };
        let r = EpisodeRecord::from(&none);
        assert_eq!(r.coverage(), None);
        assert!(r.coverage.is_finite(), "NaN never goes on the wire");
        assert!(EpisodeStats::from(&r).coverage.is_nan());
    }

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
        assert_eq!(core::mem::size_of::<EpisodeRecord>(), 48);
        assert_eq!(
            core::mem::size_of::<TransitionHeader>(),
            56 + 48 * MAX_EPISODES_PER_BATCH
        );
        assert_eq!(core::mem::size_of::<WeightsHeader>(), 40);
        assert_eq!(core::mem::size_of::<ControlMsg>(), 56);
        assert_eq!(
            core::mem::size_of::<LearnerStats>(),
            136 + 8 * (REJECT_CAUSES + 2) + 8 * 8 * MAX_ACTORS + 2 * 4 * MAX_ACTORS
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
        h.episodes_finished = 1;
        h.episodes[0].reward_per_step = f64::NAN;
        assert!(matches!(
            h.validate(0xabc, 10, 40),
            Err(HeaderError::NonFinite { .. })
        ));
        // Only the first `episodes_finished` records count.
        h.episodes_finished = 0;
        assert_eq!(h.validate(0xabc, 10, 40), Ok(()));
        h.episodes_finished = MAX_EPISODES_PER_BATCH as u32 + 1;
        assert!(matches!(
            h.validate(0xabc, 10, 40),
            Err(HeaderError::EpisodeCount { .. })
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
            Control::Join {
                actor_id: ANY_ACTOR,
                fingerprint: 7,
                pid: 99,
            },
            Control::Leave {
                actor_id: 2,
                pid: 99,
                batches_delivered: 3,
                rows_delivered: 192,
                rows_undelivered: 64,
            },
            Control::Heartbeat {
                actor_id: 15,
                pid: 1,
                policy_version: 4,
                env_steps: 1000,
                batches_delivered: 31,
            },
            Control::Scale {
                target_actors: 16,
                pid: 7,
                host: 0,
            },
            Control::Scale {
                target_actors: 2,
                pid: 7,
                host: 3,
            },
            Control::ScaleAnswer {
                pid: 7,
                target_actors: 16,
                accepted: true,
            },
            Control::ScaleAnswer {
                pid: 8,
                target_actors: 2,
                accepted: false,
            },
            Control::Shutdown,
            Control::Stop { actor_id: 3 },
            Control::Accept {
                actor_id: 0,
                pid: 5,
                run_seed: 42,
                generation: 3,
            },
            Control::Refuse {
                actor_id: 40,
                pid: 5,
                reason: RefuseReason::IdOutOfRange,
                learner_fingerprint: 0xfeed,
            },
        ];
        for c in all {
            assert_eq!(ControlMsg::from(c).decode(), Ok(c));
        }
        let mut m = ControlMsg::from(Control::Shutdown);
        m.kind = 99;
        assert_eq!(m.decode(), Err(HeaderError::UnknownKind(99)));
        let mut m = ControlMsg::from(Control::Stop { actor_id: 1 });
        m.actor_id = 16;
        assert!(matches!(m.decode(), Err(HeaderError::ActorId { .. })));
        let m = ControlMsg::from(Control::Scale {
            target_actors: 17,
            pid: 1,
            host: 0,
        });
        assert!(matches!(m.decode(), Err(HeaderError::TargetActors { .. })));
    }
}

/// Hosts [`HostStats`] holds (a run with more shows the first ones).
pub const MAX_HOSTS_SHOWN: usize = 16;

/// One remote host (gateway) as the network hub sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::HostRecord")]
pub struct HostRecord {
    /// The host name, UTF-8, zero-padded.
    pub name: [u8; 64],
    pub gateway_pid: u32,
    /// 0 connected, 1 left, 2 lost.
    pub state: u32,
    /// The hub's number for the host (`uavnes scale --host` addresses it as `index + 1`).
    pub index: u32,
    pub reserved: u32,
    /// Bit i: actor i is relayed through this host.
    pub actors: u64,
    pub batches: u64,
    pub rows: u64,
    pub bytes_in: u64,
    pub bytes_out: u64,
    /// Last round-trip time, µs; `u64::MAX` before the first.
    pub rtt_us: u64,
}

impl Default for HostRecord {
    fn default() -> HostRecord {
        HostRecord {
            name: [0; 64],
            gateway_pid: 0,
            state: 0,
            index: 0,
            reserved: 0,
            actors: 0,
            batches: 0,
            rows: 0,
            bytes_in: 0,
            bytes_out: 0,
            rtt_us: u64::MAX,
        }
    }
}

impl HostRecord {
    /// The name (None when it is not UTF-8).
    pub fn host(&self) -> Option<&str> {
        let end = self.name.iter().position(|&b| b == 0).unwrap_or(64);
        std::str::from_utf8(&self.name[..end]).ok()
    }

    pub fn set_host(&mut self, name: &str) {
        let b = name.as_bytes();
        let n = b.len().min(64);
        self.name = [0; 64];
        self.name[..n].copy_from_slice(&b[..n]);
    }
}

/// `uavnes/<run>/hosts`: the hub's view of the remote hosts, for `uavnes inspect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("uavnes::HostStats")]
pub struct HostStats {
    pub format_version: u32,
    /// Valid entries of `hosts`.
    pub n_hosts: u32,
    pub time_ns: u64,
    pub frames_dropped: u64,
    pub gateways_refused: u64,
    pub hosts: [HostRecord; MAX_HOSTS_SHOWN],
}

impl Default for HostStats {
    fn default() -> HostStats {
        HostStats {
            format_version: FORMAT_VERSION,
            n_hosts: 0,
            time_ns: 0,
            frames_dropped: 0,
            gateways_refused: 0,
            hosts: [HostRecord::default(); MAX_HOSTS_SHOWN],
        }
    }
}

impl HostStats {
    /// The valid entries, after the format version and count are checked.
    pub fn records(&self) -> Result<&[HostRecord], HeaderError> {
        check_version(self.format_version)?;
        Ok(&self.hosts[..(self.n_hosts as usize).min(MAX_HOSTS_SHOWN)])
    }
}
