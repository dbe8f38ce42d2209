//! A remote host's end: `uavnes gateway` serves the host's actors over local iceoryx2 exactly
//! as the learner does (same services, same node name, so an actor cannot tell), and relays
//! them to the learner's [`hub`](crate::hub) over Zenoh.
//!
//! - Joins go to the learner, which decides (fingerprint, id, generation); its answer comes
//!   back and is given locally. Heartbeats go up; Stop and Shutdown come down.
//! - An actor's batches leave the local buffer only against the hub's credits (see the hub's
//!   flow control), so a slow learner backs up to the actor's own `on_full`.
//! - A weights version arrives once for the host and is published once locally.
//! - An actor that leaves: its remaining batches first, then its Leave. One that dies: its
//!   remaining batches, then `Gone`.
//! - The learner unheard for `ipc.peer_timeout_ms`: the gateway stops its actors and exits.
//!
//! One thread; it sleeps on the network channel between rounds of work: at most [`TICK`] while
//! actors are connected, [`IDLE_TICK`] while none is.

use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use uavnes_learner::train::ipc::{Children, Spawner};
use uavnes_wire::{
    ANY_ACTOR, Control, ControlMsg, ControlServer, NodeRole, Recv, RunId, SignalHandlingMode,
    TransitionSubscriber, WeightsPublisher, WireParams, signals,
};
use zenoh::{Session, Wait};

use crate::frame::{Frame, Limits, f32_at, format_version};
use crate::key::{self, Key};
use crate::link::{self, Endpoint, put_frame};

/// Longest sleep between two looks at the local iceoryx2 side while actors are connected.
pub const TICK: Duration = Duration::from_millis(1);
/// The same with none: only joins to wait for (and the learner's messages, which wake it).
pub const IDLE_TICK: Duration = Duration::from_millis(20);
/// How often an unanswered Hello is sent again.
const HELLO_EVERY: Duration = Duration::from_millis(500);
/// How long an actor whose publisher is gone may take to have its Leave read before it is
/// reported dead.
const LEAVE_WAIT: Duration = Duration::from_millis(500);
/// How long the actors get to leave at the end before they are stopped.
const LEAVE_GRACE: Duration = Duration::from_secs(10);

pub struct GatewayOptions {
    pub run: RunId,
    /// This host's name in the run (letters, digits, `-`, `_`, `.`).
    pub host: String,
    pub connect: Endpoint,
    pub key: Key,
    pub params: WireParams,
    pub n_params: usize,
    /// How to start this host's actors, the ids this host may run, and how many of them to
    /// start (`uavnes scale --host` moves that number within the ids).
    pub spawn: Option<(Spawner, Vec<u32>, usize)>,
    pub zenoh_config: Option<PathBuf>,
    pub peer_timeout: Duration,
    pub heartbeat: Duration,
    /// How long to keep asking a learner that does not answer (or holds our host name).
    pub join_timeout: Duration,
}

/// How the gateway ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GatewayExit {
    /// The learner ended the run.
    Shutdown,
    /// Nothing heard from the learner for `ipc.peer_timeout_ms`.
    LearnerGone,
    Interrupted(i32),
}

#[derive(Debug, Clone)]
pub struct GatewayReport {
    pub exit: GatewayExit,
    pub batches: u64,
    pub rows: u64,
    pub bytes_up: u64,
    pub frames_dropped: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error(transparent)]
    Link(#[from] link::LinkError),
    #[error(transparent)]
    Wire(#[from] uavnes_wire::WireError),
    #[error(transparent)]
    Supervisor(#[from] uavnes_learner::train::ipc::SupervisorError),
    #[error("the learner refused this gateway: {0}")]
    Refused(String),
    #[error("no answer from a learner of run {run} at {endpoint} within {secs} s")]
    NoAnswer {
        run: RunId,
        endpoint: Endpoint,
        secs: u64,
    },
    #[error("invalid host name {0:?}: letters, digits, '-', '_', '.', at most 64")]
    HostName(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("interrupted by {0} before the learner answered")]
    Interrupted(&'static str),
    #[error("random source: {0}")]
    Random(#[from] std::io::Error),
}

struct Slot {
    sub: TransitionSubscriber,
    pid: u32,
    credits: u32,
    leave: Option<ControlMsg>,
    /// When its publisher was first found gone. An actor that leaves drops its publisher
    /// before its Leave is read: it counts as dead only after [`LEAVE_WAIT`] without one.
    gone_since: Option<Instant>,
}

struct Gateway {
    opts: GatewayOptions,
    limits: Limits,
    session: Session,
    rx: mpsc::Receiver<Vec<u8>>,
    host_token: u64,
    run_token: u64,
    up_key: String,
    buf: Vec<u8>,
    rows_buf: Vec<u8>,
    last_heard: Instant,
    slots: Vec<Option<Slot>>,
    children: Option<Children>,
    shutting_down: Option<Instant>,
    report: GatewayReport,
    next_housekeeping: Instant,
    // Last: ports before their node.
    control: ControlServer,
    weights: WeightsPublisher,
    node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

/// Runs the gateway until the learner ends the run, is gone, or a signal comes.
pub fn run(opts: GatewayOptions) -> Result<GatewayReport, GatewayError> {
    if !crate::hub::valid_host(&opts.host) {
        return Err(GatewayError::HostName(opts.host.clone()));
    }
    opts.params.validate()?;
    let session = link::connect(
        &opts.connect,
        opts.zenoh_config.as_deref(),
        opts.join_timeout,
        opts.peer_timeout,
    )?;
    let (tx, rx) = mpsc::channel::<Vec<u8>>();
    let mut subs = Vec::new();
    for key in [
        link::down_key(&opts.run, &opts.host),
        link::all_key(&opts.run),
    ] {
        let tx = tx.clone();
        subs.push(
            session
                .declare_subscriber(key)
                .callback(move |s| {
                    let _ = tx.send(s.payload().to_bytes().into_owned());
                })
                .wait()
                .map_err(|e| GatewayError::Zenoh(e.to_string()))?,
        );
    }
    let limits = Limits {
        max_batch_values: opts.params.max_batch_rows * opts.params.row_len,
        n_params: opts.n_params,
    };
    let up_key = link::up_key(&opts.run);
    let (host_token, run_token, run_seed, weights) = hello(&opts, &session, &rx, &limits, &up_key)?;
    // Our own host's services, as a learner's: leftovers of a crashed gateway go first.
    uavnes_wire::remove_run_files(&opts.run)?;
    let node =
        uavnes_wire::create_node_with(&opts.run, NodeRole::Learner, SignalHandlingMode::Disabled)?;
    let control = ControlServer::open(&node, &opts.run, &opts.params)?;
    let weights_pub = WeightsPublisher::create(&node, &opts.run, &opts.params, opts.n_params)?;
    if let Some(w) = weights {
        publish_weights(&weights_pub, &w, &limits)?;
    }
    let mut children = None;
    if let Some((spawner, ids, start)) = &opts.spawn {
        let mut spawner = spawner.clone();
        spawner.seed = run_seed;
        let mut c = Children::new(spawner);
        for &id in ids.iter().take(*start) {
            c.spawn(id, 0)?;
        }
        children = Some(c);
    }
    let now = Instant::now();
    let mut g = Gateway {
        limits,
        session,
        rx,
        host_token,
        run_token,
        up_key,
        buf: Vec::new(),
        rows_buf: Vec::new(),
        last_heard: now,
        slots: (0..opts.params.max_actors).map(|_| None).collect(),
        children,
        shutting_down: None,
        report: GatewayReport {
            exit: GatewayExit::Shutdown,
            batches: 0,
            rows: 0,
            bytes_up: 0,
            frames_dropped: 0,
        },
        next_housekeeping: now,
        control,
        weights: weights_pub,
        node,
        opts,
    };
    let exit = g.serve()?;
    g.report.exit = exit;
    let bye = Frame::Bye {
        token: g.host_token,
    };
    g.up(&bye);
    drop(subs);
    let run = g.opts.run.clone();
    let report = g.report.clone();
    drop(g);
    uavnes_wire::run::remove_run_files_if_last(&run, Duration::from_secs(2));
    Ok(report)
}

type Welcome = (u64, u64, u64, Option<Vec<u8>>);

/// Hello until Welcome (or a refusal that will not pass); returns the tokens, the run seed and
/// the weights frame if one came with the Welcome.
fn hello(
    opts: &GatewayOptions,
    session: &Session,
    rx: &mpsc::Receiver<Vec<u8>>,
    limits: &Limits,
    up_key: &str,
) -> Result<Welcome, GatewayError> {
    let nonce = key::random_u64()?;
    let mut buf = Vec::new();
    Frame::Hello {
        host: &opts.host,
        key: opts.key,
        fingerprint: opts.params.fingerprint,
        format_version: format_version(),
        gateway_pid: std::process::id(),
        nonce,
    }
    .encode(&mut buf);
    let start = Instant::now();
    let mut sent: Option<Instant> = None;
    let mut welcome = None;
    let mut weights = None;
    let mut said_retry = false;
    loop {
        if welcome.is_none() && sent.is_none_or(|t| t.elapsed() >= HELLO_EVERY) {
            link::put_bytes(session, up_key, &buf);
            sent = Some(Instant::now());
        }
        if let Some(s) = signals::requested() {
            return Err(GatewayError::Interrupted(signals::name(s)));
        }
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(bytes) => match Frame::decode(&bytes, limits) {
                Ok(Frame::Welcome {
                    nonce: n,
                    host_token,
                    run_token,
                    run_seed,
                }) if n == nonce => welcome = Some((host_token, run_token, run_seed)),
                Ok(Frame::Refused {
                    nonce: n,
                    retry,
                    reason,
                }) if n == nonce => {
                    if !retry {
                        return Err(GatewayError::Refused(reason.to_string()));
                    }
                    if !said_retry {
                        said_retry = true;
                        eprintln!("uavnes: gateway: {reason}; asking again");
                    }
                }
                Ok(Frame::Weights { token, .. })
                    if welcome.is_some_and(|w| w.1 == token) || welcome.is_none() =>
                {
                    weights = Some(bytes.clone());
                }
                _ => {}
            },
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(GatewayError::Zenoh("the session closed".into()));
            }
        }
        if let Some((h, r, s)) = welcome {
            // The weights follow the Welcome at once when the learner has published any.
            if weights.is_some() || sent.is_some_and(|t| t.elapsed() > HELLO_EVERY) {
                let weights = weights.filter(|w| {
                    matches!(Frame::decode(w, limits), Ok(Frame::Weights { token, .. }) if token == r)
                });
                return Ok((h, r, s, weights));
            }
        }
        if start.elapsed() > opts.join_timeout {
            return Err(GatewayError::NoAnswer {
                run: opts.run.clone(),
                endpoint: opts.connect.clone(),
                secs: opts.join_timeout.as_secs(),
            });
        }
    }
}

fn publish_weights(
    w: &WeightsPublisher,
    frame: &[u8],
    limits: &Limits,
) -> Result<(), GatewayError> {
    if let Ok(Frame::Weights {
        version,
        explore,
        params,
        ..
    }) = Frame::decode(frame, limits)
    {
        w.loan()?
            .write_from_fn(|k| f32_at(params, k))
            .send(version, explore)?;
    }
    Ok(())
}

impl Gateway {
    fn up(&mut self, f: &Frame<'_>) {
        self.report.bytes_up += put_frame(&self.session, &self.up_key, &mut self.buf, f);
    }

    fn control_up(&mut self, c: Control) {
        let token = self.host_token;
        self.up(&Frame::Control {
            token,
            msg: ControlMsg::from(c),
        });
    }

    fn serve(&mut self) -> Result<GatewayExit, GatewayError> {
        loop {
            if let Some(sig) = signals::requested()
                && self.shutting_down.is_none()
            {
                eprintln!(
                    "uavnes: gateway {}: interrupted by {}; stopping its actors",
                    self.opts.host,
                    signals::name(sig)
                );
                self.begin_shutdown();
                self.report.exit = GatewayExit::Interrupted(sig);
            }
            let idle = self.slots.iter().all(Option::is_none);
            match self.rx.recv_timeout(if idle { IDLE_TICK } else { TICK }) {
                Ok(bytes) => {
                    self.on_frame(&bytes)?;
                    while let Ok(bytes) = self.rx.try_recv() {
                        self.on_frame(&bytes)?;
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(GatewayError::Zenoh("the session closed".into()));
                }
            }
            self.local_control()?;
            self.relay_batches()?;
            if Instant::now() >= self.next_housekeeping {
                self.next_housekeeping = Instant::now() + Duration::from_millis(100);
                self.housekeeping()?;
            }
            if self.last_heard.elapsed() > self.opts.peer_timeout {
                eprintln!(
                    "uavnes: gateway {}: the learner is gone (nothing heard for {} ms); stopping its actors",
                    self.opts.host,
                    self.opts.peer_timeout.as_millis()
                );
                self.control.send(Control::Shutdown)?;
                if let Some(c) = self.children.as_mut() {
                    c.stop_all(Duration::from_secs(2));
                }
                return Ok(GatewayExit::LearnerGone);
            }
            if let Some(t) = self.shutting_down {
                let live = self.children.as_ref().is_some_and(|c| !c.live.is_empty());
                let slots = self.slots.iter().any(Option::is_some);
                if (!live && !slots) || t.elapsed() > LEAVE_GRACE {
                    if let Some(c) = self.children.as_mut() {
                        c.stop_all(Duration::from_secs(2));
                    }
                    return Ok(match self.report.exit {
                        GatewayExit::Interrupted(s) => GatewayExit::Interrupted(s),
                        _ => GatewayExit::Shutdown,
                    });
                }
            }
        }
    }

    fn begin_shutdown(&mut self) {
        if self.shutting_down.is_none() {
            self.shutting_down = Some(Instant::now());
            let _ = self.control.send(Control::Shutdown);
            if let Some(c) = self.children.as_mut() {
                let now = Instant::now();
                for ch in &mut c.live {
                    ch.stop_requested.get_or_insert(now);
                }
            }
        }
    }

    fn drop_frame(&mut self, why: String) {
        self.report.frames_dropped += 1;
        if self.report.frames_dropped <= 10 {
            eprintln!(
                "uavnes: gateway {}: dropped a network message: {why}",
                self.opts.host
            );
        }
    }

    fn on_frame(&mut self, bytes: &[u8]) -> Result<(), GatewayError> {
        let f = match Frame::decode(bytes, &self.limits) {
            Ok(f) => f,
            Err(e) => {
                self.drop_frame(e.to_string());
                return Ok(());
            }
        };
        let ours = |t: u64| t == self.host_token || t == self.run_token;
        match f {
            Frame::Welcome { .. } | Frame::Refused { .. } => {}
            Frame::Ping { token, sent_ns } if ours(token) => {
                self.last_heard = Instant::now();
                let token = self.host_token;
                self.up(&Frame::Pong { token, sent_ns });
            }
            Frame::Weights { token, .. } if ours(token) => {
                self.last_heard = Instant::now();
                publish_weights(&self.weights, bytes, &self.limits)?;
            }
            Frame::Credit {
                token,
                actor_id,
                batches,
            } if ours(token) => {
                self.last_heard = Instant::now();
                if let Some(Some(s)) = self.slots.get_mut(actor_id as usize) {
                    s.credits = s.credits.saturating_add(batches);
                }
            }
            Frame::Control { token, msg } if ours(token) => {
                self.last_heard = Instant::now();
                match msg.decode() {
                    Ok(c) => self.on_learner(c)?,
                    Err(e) => self.drop_frame(format!("control message: {e}")),
                }
            }
            _ => self.drop_frame("a frame with a token this gateway was not given".into()),
        }
        Ok(())
    }

    fn on_learner(&mut self, c: Control) -> Result<(), GatewayError> {
        match c {
            Control::Accept { actor_id, pid, .. } => {
                if actor_id != ANY_ACTOR
                    && (actor_id as usize) < self.slots.len()
                    && self.slots[actor_id as usize].is_none()
                {
                    let sub = TransitionSubscriber::open(
                        &self.node,
                        &self.opts.run,
                        actor_id,
                        &self.opts.params,
                    )?;
                    self.slots[actor_id as usize] = Some(Slot {
                        sub,
                        pid,
                        credits: self.opts.params.subscriber_buffer as u32,
                        leave: None,
                        gone_since: None,
                    });
                }
                self.control.send(c)?;
                self.weights.update_connections()?;
            }
            Control::Shutdown => {
                self.begin_shutdown();
            }
            Control::Scale {
                target_actors, pid, ..
            } => {
                let (heading, accepted) = self.scale_to(target_actors as usize)?;
                self.control_up(Control::ScaleAnswer {
                    pid,
                    target_actors: heading as u32,
                    accepted,
                });
            }
            Control::Refuse {
                actor_id,
                pid,
                reason,
                ..
            } => {
                eprintln!(
                    "uavnes: gateway {}: the learner refused actor {actor_id} (pid {pid}): {reason}",
                    self.opts.host
                );
                self.control.send(c)?;
            }
            Control::Stop { .. } => {
                self.control.send(c)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Starts or stops this host's actors towards `target`, within its ids (`--ids`); returns
    /// the count it heads for and whether it could.
    fn scale_to(&mut self, target: usize) -> Result<(usize, bool), GatewayError> {
        let Some((_, ids, _)) = &self.opts.spawn else {
            eprintln!(
                "uavnes: gateway {}: scale: it was started without --ids",
                self.opts.host
            );
            return Ok((0, false));
        };
        let ids = ids.clone();
        if self.shutting_down.is_some() {
            return Ok((0, false));
        }
        let c = self.children.as_mut().expect("children exist with --ids");
        let running: Vec<u32> = ids
            .iter()
            .copied()
            .filter(|&id| c.by_id(id).is_some_and(|ch| ch.stop_requested.is_none()))
            .collect();
        let heading = target.min(ids.len());
        if heading > running.len() {
            let start: Vec<u32> = ids
                .iter()
                .copied()
                .filter(|&id| c.by_id(id).is_none())
                .take(heading - running.len())
                .collect();
            for &id in &start {
                c.spawn(id, 0)?;
            }
            eprintln!(
                "uavnes: gateway {}: scale to {heading}: starting actor(s) {start:?}",
                self.opts.host
            );
        } else if heading < running.len() {
            let stop = running[heading..].to_vec();
            let now = Instant::now();
            for &id in &stop {
                if let Some(ch) = c.by_id_mut(id) {
                    ch.stop_requested.get_or_insert(now);
                }
                self.control.send(Control::Stop { actor_id: id })?;
            }
            eprintln!(
                "uavnes: gateway {}: scale to {heading}: stopping actor(s) {stop:?}",
                self.opts.host
            );
        }
        Ok((heading, heading == target))
    }

    /// Control messages of this host's actors go to the learner (Leave after their batches).
    fn local_control(&mut self) -> Result<(), GatewayError> {
        self.control.take_events()?;
        loop {
            let c = match self.control.receive()? {
                Recv::Empty => return Ok(()),
                Recv::Rejected(_) => continue,
                Recv::Msg(c) => c,
            };
            match c {
                Control::Join { .. } | Control::Heartbeat { .. } => self.control_up(c),
                Control::Leave { actor_id, pid, .. } => {
                    match self.slots.get_mut(actor_id as usize) {
                        Some(Some(s)) if s.pid == pid => s.leave = Some(ControlMsg::from(c)),
                        _ => self.control_up(c),
                    }
                }
                Control::Scale { pid, .. } => {
                    self.control.send(Control::ScaleAnswer {
                        pid,
                        target_actors: 0,
                        accepted: false,
                    })?;
                }
                _ => {}
            }
        }
    }

    /// Batches out, as far as credits go; Leave or Gone once an actor's buffer is empty.
    fn relay_batches(&mut self) -> Result<(), GatewayError> {
        let token = self.host_token;
        for i in 0..self.slots.len() {
            let Some(s) = self.slots[i].as_mut() else {
                continue;
            };
            s.sub.take_events()?;
            while s.credits > 0 {
                let rows_buf = &mut self.rows_buf;
                let mut header = None;
                let got = s.sub.receive(|h, rows| {
                    rows_buf.clear();
                    crate::frame::put_f32s(rows_buf, rows);
                    header = Some(*h);
                })?;
                match got {
                    Recv::Msg(()) => {
                        let h = header.expect("set by receive");
                        s.credits -= 1;
                        self.report.batches += 1;
                        self.report.rows += u64::from(h.rows);
                        let f = Frame::Batch {
                            token,
                            header: h,
                            rows: &self.rows_buf,
                        };
                        self.report.bytes_up +=
                            put_frame(&self.session, &self.up_key, &mut self.buf, &f);
                    }
                    Recv::Rejected(_) => {}
                    Recv::Empty => break,
                }
            }
            let s = self.slots[i].as_mut().expect("slot");
            let dead = s.gone_since.is_some_and(|t| t.elapsed() >= LEAVE_WAIT);
            if (s.leave.is_some() || dead) && !s.sub.has_samples()? {
                let s = self.slots[i].take().expect("slot");
                match s.leave {
                    Some(m) => {
                        let c = m.decode().expect("encoded here");
                        self.control_up(c);
                    }
                    None => {
                        eprintln!(
                            "uavnes: gateway {}: actor {i} (pid {}) died",
                            self.opts.host, s.pid
                        );
                        self.up(&Frame::Gone {
                            token,
                            actor_id: i as u32,
                            pid: s.pid,
                        });
                    }
                }
            }
        }
        Ok(())
    }

    fn housekeeping(&mut self) -> Result<(), GatewayError> {
        if let Some(c) = self.children.as_mut() {
            c.enforce_stops(Duration::from_secs(3));
            for r in c.reap() {
                if !r.status.success() && r.stop_requested {
                    continue;
                }
                if !r.status.success() {
                    eprintln!(
                        "uavnes: gateway {}: actor {} (pid {}) {} (log: {})",
                        self.opts.host,
                        r.id,
                        r.pid,
                        uavnes_learner::train::ipc::describe_status(&r.status),
                        r.log.display()
                    );
                }
            }
        }
        // A SIGKILLed actor is found dead only when somebody looks (its ports go, so its
        // publisher count drops to 0 and relay_batches reports it).
        uavnes_wire::cleanup_dead(&self.node);
        // Leaves first: an actor that leaves may drop its publisher before its Leave is read.
        self.local_control()?;
        for s in self.slots.iter_mut().flatten() {
            if s.leave.is_none() && s.sub.publisher_count() == 0 {
                s.gone_since.get_or_insert_with(Instant::now);
            }
        }
        self.weights.update_connections()?;
        Ok(())
    }
}
