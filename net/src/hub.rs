//! The learner's end of the network: a thread in the learner process that stands in, on the
//! learner's own iceoryx2 services, for every actor of every remote host.
//!
//! For the learner a remote actor is an actor like any other: the hub creates its
//! `transitions/<id>` publisher, sends its Join (with a pid of the hub's making, see
//! [`relay_pid`]), republishes its batches under the actor's own header
//! ([`TransitionPublisher::send_relayed`]: sequence numbers, policy versions and episode records
//! go through unchanged), and forwards its Heartbeats and its Leave. So the learner's join
//! checks, generations, lockstep rounds, rate limiter and row accounting apply unchanged.
//!
//! Flow control is by credit: a gateway may have `ipc.subscriber_buffer` batches of an actor on
//! their way, and gets a credit back for each batch the hub has put into the learner's shared
//! memory. So a learner that takes rows slowly (`on_full = "block"`, or the rate limiter)
//! fills its buffer, then the hub's queue, then the gateway's local buffer, and the actor's
//! publisher meets its own `on_full` exactly as it would on the learner's host.
//!
//! A gateway unheard for `ipc.peer_timeout_ms` is lost: the hub drops its actors' publishers,
//! the learner finds them gone at its next housekeeping and goes on with the rest.
//!
//! The thread sleeps in Zenoh's receive between rounds of work (at most [`TICK`] with gateways
//! connected, [`IDLE_TICK`] without); the iceoryx2 side (the learner's replies, new weights,
//! buffer space) is looked at on every wake.

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ipc};
use serde::Serialize;
use uavnes_wire::{
    ANY_ACTOR, Control, ControlClient, ControlMsg, HostStats, HostsPublisher, MAX_HOSTS_SHOWN,
    NodeRole, Recv, RefuseReason, RunId, SignalHandlingMode, TransitionHeader, TransitionPublisher,
    WeightsSubscriber, WireParams, monotonic_ns,
};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use crate::frame::{Frame, Limits, f32_at, format_version};
use crate::key::{self, Key};
use crate::link::{self, Endpoint, put_frame};

/// Longest sleep between two looks at the iceoryx2 side while gateways are connected.
pub const TICK: Duration = Duration::from_millis(1);
/// The same with no gateway: nothing to relay, only a Hello to wait for (it wakes the hub).
pub const IDLE_TICK: Duration = Duration::from_millis(50);
/// Frames handled per wake before the iceoryx2 side is looked at again.
const FRAMES_PER_WAKE: usize = 256;
/// How often the hosts' figures go out to `uavnes inspect`.
const HOSTS_STATS_EVERY: Duration = Duration::from_millis(500);
/// Most hosts (bounded by the pids [`relay_pid`] can make).
pub const MAX_HOSTS: usize = 256;

/// What the hub needs.
#[derive(Debug, Clone)]
pub struct HubOptions {
    pub run: RunId,
    pub params: WireParams,
    pub n_params: usize,
    pub run_seed: u64,
    pub key: Key,
    pub listen: Endpoint,
    /// A Zenoh config file (TLS, interfaces); the endpoint and scouting are set over it.
    pub zenoh_config: Option<std::path::PathBuf>,
    pub peer_timeout: Duration,
    pub heartbeat: Duration,
}

/// One remote host as the hub sees it (for `inspect` and the run summary).
#[derive(Debug, Clone, Default, Serialize)]
pub struct HostView {
    pub host: String,
    /// The hub's number for it (`uavnes scale --host` addresses it).
    pub index: u32,
    pub gateway_pid: u32,
    pub actors: Vec<u32>,
    pub batches: u64,
    pub rows: u64,
    pub bytes_in: u64,
    pub bytes_out: u64,
    pub rtt_us: Option<u64>,
    /// "connected", "left", "lost"; in the final view, "connected at the end" for a gateway
    /// still there when the learner stopped.
    pub state: String,
}

/// The hub's counters and its messages for the learner's output.
#[derive(Debug, Clone, Default, Serialize)]
pub struct HubView {
    pub hosts: Vec<HostView>,
    /// Frames that were not frames, or came with a token nobody was given.
    pub frames_dropped: u64,
    pub gateways_refused: u64,
    #[serde(skip)]
    pub messages: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum HubError {
    #[error(transparent)]
    Link(#[from] link::LinkError),
    #[error(transparent)]
    Wire(#[from] uavnes_wire::WireError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("random source: {0}")]
    Random(#[from] std::io::Error),
}

/// The running hub; stop it after the learner's transport has finished.
pub struct Hub {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    view: Arc<Mutex<HubView>>,
    endpoint: Endpoint,
}

impl Hub {
    /// Listens (an error if the address is taken), then serves gateways on a thread of its
    /// own. Start it after the learner's services exist.
    pub fn start(opts: HubOptions) -> Result<Hub, HubError> {
        let session = link::listen(
            &opts.listen,
            opts.zenoh_config.as_deref(),
            opts.peer_timeout,
        )?;
        let up = session
            .declare_subscriber(link::up_key(&opts.run))
            .wait()
            .map_err(|e| HubError::Zenoh(e.to_string()))?;
        let stop = Arc::new(AtomicBool::new(false));
        let view = Arc::new(Mutex::new(HubView::default()));
        let run_token = key::random_u64()?;
        let endpoint = opts.listen.clone();
        let (stop2, view2) = (stop.clone(), view.clone());
        let thread = std::thread::Builder::new()
            .name("uavnes-hub".into())
            .spawn(move || {
                let say = view2.clone();
                if let Err(e) = serve(opts, session, up, run_token, stop2, view2) {
                    say.lock()
                        .expect("hub view")
                        .messages
                        .push(format!("network hub stopped: {e}"));
                }
            })
            .map_err(HubError::Random)?;
        Ok(Hub {
            stop,
            thread: Some(thread),
            view,
            endpoint,
        })
    }

    pub fn endpoint(&self) -> &Endpoint {
        &self.endpoint
    }

    /// Messages since the last call (joins, refusals, lost gateways), one line each.
    pub fn take_messages(&self) -> Vec<String> {
        std::mem::take(&mut self.view.lock().expect("hub view").messages)
    }

    pub fn view(&self) -> HubView {
        self.view.lock().expect("hub view").clone()
    }

    /// Stops the thread (its remote actors' publishers go with it) and returns the final view.
    pub fn stop(mut self) -> HubView {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.view()
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The pid the learner knows a remote actor by: bit 31 set (no local pid has it), the host's
/// index in bits 22..30, the actor's own pid (below 2^22 on Linux) in the rest.
pub fn relay_pid(host_index: u32, remote_pid: u32) -> u32 {
    0x8000_0000 | ((host_index & 0xff) << 22) | (remote_pid & 0x3f_ffff)
}

enum Pending {
    Batch {
        header: Box<TransitionHeader>,
        rows: Vec<u8>,
    },
    Leave(ControlMsg),
    Gone,
}

struct RemoteActor {
    remote_pid: u32,
    publisher: Option<TransitionPublisher>,
    pending: VecDeque<Pending>,
    /// Batches the gateway may still send (as the hub counts).
    credits_due: u32,
}

struct Host {
    name: String,
    index: u32,
    token: u64,
    nonce: u64,
    gateway_pid: u32,
    last_heard: Instant,
    actors: BTreeMap<u32, RemoteActor>,
    /// Reserved-id requests (`Join` with `ANY_ACTOR`) by the actor's own pid.
    asking: Vec<u32>,
    view: HostView,
    bye: bool,
}

struct State {
    opts: HubOptions,
    limits: Limits,
    session: Session,
    run_token: u64,
    control: ControlClient,
    hosts: Vec<Host>,
    next_index: u32,
    weights_version: u64,
    weights_frame: Vec<u8>,
    buf: Vec<u8>,
    shared: Arc<Mutex<HubView>>,
    frames_dropped: u64,
    refused: u64,
    messages: Vec<String>,
    next_ping: Instant,
    /// Hosts that left or were lost.
    finished: Vec<HostView>,
    next_hosts_stats: Instant,
    /// Nonces of Hellos told to retry (said once each).
    told_retry: Vec<u64>,
    /// Last: the ports above go before their node.
    node: Node<ipc::Service>,
}

fn serve(
    opts: HubOptions,
    session: Session,
    up: Subscriber<FifoChannelHandler<Sample>>,
    run_token: u64,
    stop: Arc<AtomicBool>,
    shared: Arc<Mutex<HubView>>,
) -> Result<(), HubError> {
    let node =
        uavnes_wire::create_node_with(&opts.run, NodeRole::Relay, SignalHandlingMode::Disabled)?;
    let control = ControlClient::open(&node, &opts.run, &opts.params)?;
    let weights = WeightsSubscriber::open(&node, &opts.run, &opts.params, Some(opts.n_params))?;
    let hosts_stats = HostsPublisher::create(&node, &opts.run)?;
    let mut s = State {
        limits: Limits {
            max_batch_values: opts.params.max_batch_rows * opts.params.row_len,
            n_params: opts.n_params,
        },
        opts,
        session,
        run_token,
        control,
        hosts: Vec::new(),
        next_index: 0,
        weights_version: 0,
        weights_frame: Vec::new(),
        buf: Vec::new(),
        shared,
        frames_dropped: 0,
        refused: 0,
        messages: Vec::new(),
        next_ping: Instant::now(),
        finished: Vec::new(),
        next_hosts_stats: Instant::now(),
        told_retry: Vec::new(),
        node,
    };
    s.say(format!("listening for gateways on {}", s.opts.listen));
    while !stop.load(Ordering::Relaxed) {
        let mut first = up
            .recv_timeout(if s.hosts.is_empty() { IDLE_TICK } else { TICK })
            .map_err(|e| HubError::Zenoh(e.to_string()))?;
        let mut n = 0;
        while let Some(sample) = first.take() {
            let bytes = sample.payload().to_bytes();
            s.on_frame(&bytes);
            n += 1;
            if n < FRAMES_PER_WAKE {
                first = up.try_recv().map_err(|e| HubError::Zenoh(e.to_string()))?;
            }
        }
        s.on_learner()?;
        if let Recv::Msg((version, explore)) = weights.receive_latest(|h, p| {
            let v = h.version;
            let explore = h.explore != 0;
            if v > s.weights_version {
                let mut bytes = Vec::with_capacity(p.len() * 4);
                crate::frame::put_f32s(&mut bytes, p);
                Frame::Weights {
                    token: s.run_token,
                    version: v,
                    explore,
                    params: &bytes,
                }
                .encode(&mut s.weights_frame);
            }
            (v, explore)
        })? && version > s.weights_version
        {
            let _ = explore;
            s.weights_version = version;
            if !s.hosts.is_empty() {
                let all = link::all_key(&s.opts.run);
                let frame = std::mem::take(&mut s.weights_frame);
                s.put(&all, &frame);
                for h in &mut s.hosts {
                    h.view.bytes_out += frame.len() as u64;
                }
                s.weights_frame = frame;
            }
        }
        s.flush()?;
        s.housekeeping();
        s.publish_view();
        if s.next_hosts_stats <= Instant::now() {
            s.next_hosts_stats = Instant::now() + HOSTS_STATS_EVERY;
            hosts_stats.publish(&s.host_stats())?;
        }
    }
    // Actors of hosts still connected: their publishers go with this thread.
    for h in &mut s.hosts {
        h.view.state = if h.bye {
            "left".into()
        } else {
            "connected at the end".into()
        };
    }
    s.publish_view();
    Ok(())
}

impl State {
    fn say(&mut self, m: String) {
        self.messages.push(m);
    }

    fn put(&self, key: &str, bytes: &[u8]) {
        link::put_bytes(&self.session, key, bytes);
    }

    fn send_host(&mut self, i: usize, f: &Frame<'_>) {
        let key = link::down_key(&self.opts.run, &self.hosts[i].name);
        self.hosts[i].view.bytes_out += put_frame(&self.session, &key, &mut self.buf, f);
    }

    fn host_by_token(&self, token: u64) -> Option<usize> {
        self.hosts.iter().position(|h| h.token == token)
    }

    fn drop_frame(&mut self, why: String) {
        self.frames_dropped += 1;
        if self.frames_dropped <= 10 {
            self.say(format!("dropped a network message: {why}"));
        }
    }

    fn on_frame(&mut self, bytes: &[u8]) {
        let f = match Frame::decode(bytes, &self.limits) {
            Ok(f) => f,
            Err(e) => return self.drop_frame(e.to_string()),
        };
        if let Frame::Hello {
            host,
            key,
            fingerprint,
            format_version: fv,
            gateway_pid,
            nonce,
        } = f
        {
            return self.on_hello(host, &key, fingerprint, fv, gateway_pid, nonce);
        }
        let token = match f {
            Frame::Control { token, .. }
            | Frame::Batch { token, .. }
            | Frame::Gone { token, .. }
            | Frame::Pong { token, .. }
            | Frame::Bye { token } => token,
            _ => return self.drop_frame("a frame the hub does not take".into()),
        };
        let Some(i) = self.host_by_token(token) else {
            return self.drop_frame("a token no gateway was given".into());
        };
        let h = &mut self.hosts[i];
        h.last_heard = Instant::now();
        h.view.bytes_in += bytes.len() as u64;
        match f {
            Frame::Control { msg, .. } => self.on_control(i, msg),
            Frame::Batch { header, rows, .. } => self.on_batch(i, header, rows),
            Frame::Gone { actor_id, .. } => {
                if let Some(a) = self.hosts[i].actors.get_mut(&actor_id) {
                    a.pending.push_back(Pending::Gone);
                }
            }
            Frame::Pong { sent_ns, .. } => {
                let rtt = monotonic_ns().saturating_sub(sent_ns) / 1000;
                self.hosts[i].view.rtt_us = Some(rtt);
            }
            Frame::Bye { .. } => self.hosts[i].bye = true,
            _ => {}
        }
    }

    fn on_hello(
        &mut self,
        host: &str,
        key: &Key,
        fingerprint: u64,
        fv: u32,
        gateway_pid: u32,
        nonce: u64,
    ) {
        let refuse_as = |s: &mut State, retry: bool, reason: String| {
            // A gateway told to retry asks every half second: one line for it.
            let first = !retry || !s.told_retry.contains(&nonce);
            if retry && first {
                if s.told_retry.len() >= 64 {
                    s.told_retry.remove(0);
                }
                s.told_retry.push(nonce);
            }
            if first {
                s.refused += 1;
                s.say(format!(
                    "refused gateway {host:?} (pid {gateway_pid}): {reason}"
                ));
            }
            let mut buf = Vec::new();
            Frame::Refused {
                nonce,
                retry,
                reason: &reason,
            }
            .encode(&mut buf);
            if valid_host(host) {
                s.put(&link::down_key(&s.opts.run, host), &buf);
            }
        };
        let refuse = |s: &mut State, reason: String| refuse_as(s, false, reason);
        if let Some(i) = self.hosts.iter().position(|h| h.name == host) {
            if self.hosts[i].nonce == nonce {
                // Our Welcome was not seen: say it again.
                return self.welcome(i);
            }
            return refuse_as(
                self,
                true,
                format!(
                    "host name {host:?} is taken by a gateway still connected (pid {})",
                    self.hosts[i].gateway_pid
                ),
            );
        }
        if !valid_host(host) {
            return refuse(
                self,
                "host name: letters, digits, '-', '_', '.' only".into(),
            );
        }
        if !key::same(key, &self.opts.key) {
            return refuse(
                self,
                "wrong run key (see the learner's RUN_DIR/net.key)".into(),
            );
        }
        if fv != format_version() {
            return refuse(
                self,
                format!(
                    "wire format version {fv}, the learner's is {}",
                    format_version()
                ),
            );
        }
        if fingerprint != self.opts.params.fingerprint {
            return refuse(
                self,
                format!(
                    "config fingerprint {fingerprint:016x} differs from the learner's {:016x}",
                    self.opts.params.fingerprint
                ),
            );
        }
        if self.hosts.len() >= MAX_HOSTS {
            return refuse(self, format!("{MAX_HOSTS} gateways are connected already"));
        }
        let Ok(token) = key::random_u64() else {
            return refuse(self, "the learner's random source failed".into());
        };
        let index = self.next_index;
        self.next_index = (self.next_index + 1) % MAX_HOSTS as u32;
        self.hosts.push(Host {
            name: host.to_string(),
            index,
            token,
            nonce,
            gateway_pid,
            last_heard: Instant::now(),
            actors: BTreeMap::new(),
            asking: Vec::new(),
            view: HostView {
                host: host.to_string(),
                index,
                gateway_pid,
                state: "connected".into(),
                ..Default::default()
            },
            bye: false,
        });
        let i = self.hosts.len() - 1;
        self.say(format!(
            "gateway {host:?} (pid {gateway_pid}) connected; {} host(s)",
            self.hosts.len()
        ));
        self.welcome(i);
    }

    fn welcome(&mut self, i: usize) {
        let f = Frame::Welcome {
            nonce: self.hosts[i].nonce,
            host_token: self.hosts[i].token,
            run_token: self.run_token,
            run_seed: self.opts.run_seed,
        };
        self.send_host(i, &f);
        if self.weights_version > 0 {
            let key = link::down_key(&self.opts.run, &self.hosts[i].name);
            self.put(&key, &self.weights_frame);
            self.hosts[i].view.bytes_out += self.weights_frame.len() as u64;
        }
    }

    /// A control message from a remote actor: forwarded with the pid the learner knows it by.
    fn on_control(&mut self, i: usize, msg: ControlMsg) {
        let c = match msg.decode() {
            Ok(c) => c,
            Err(e) => return self.drop_frame(format!("control message: {e}")),
        };
        let index = self.hosts[i].index;
        match c {
            Control::Join { actor_id, pid, .. } => {
                let local = relay_pid(index, pid);
                if actor_id == ANY_ACTOR {
                    if !self.hosts[i].asking.contains(&pid) {
                        self.hosts[i].asking.push(pid);
                    }
                } else {
                    let taken_elsewhere = self
                        .hosts
                        .iter()
                        .enumerate()
                        .any(|(k, h)| k != i && h.actors.contains_key(&actor_id));
                    if taken_elsewhere {
                        return self.refuse_remote(i, actor_id, pid, RefuseReason::IdTaken);
                    }
                    if !self.hosts[i].actors.contains_key(&actor_id) {
                        let publisher = match self.relay_publisher(actor_id) {
                            Ok(p) => p,
                            Err(e) => {
                                self.say(format!(
                                    "gateway {:?}: actor {actor_id} cannot be relayed: {e}",
                                    self.hosts[i].name
                                ));
                                return self.refuse_remote(i, actor_id, pid, RefuseReason::IdTaken);
                            }
                        };
                        self.hosts[i].actors.insert(
                            actor_id,
                            RemoteActor {
                                remote_pid: pid,
                                publisher: Some(publisher),
                                pending: VecDeque::new(),
                                credits_due: 0,
                            },
                        );
                    }
                }
                self.tell_learner(c.with_pid(local));
            }
            Control::Heartbeat { pid, .. } => self.tell_learner(c.with_pid(relay_pid(index, pid))),
            Control::Leave { actor_id, pid, .. } => {
                let leave = ControlMsg::from(c.with_pid(relay_pid(index, pid)));
                match self.hosts[i].actors.get_mut(&actor_id) {
                    // After the batches before it.
                    Some(a) => a.pending.push_back(Pending::Leave(leave)),
                    None => self.tell_learner(leave.decode().expect("encoded here")),
                }
            }
            Control::ScaleAnswer { .. } => self.tell_learner(c),
            other => self.drop_frame(format!("control message {other:?} from a gateway")),
        }
    }

    fn relay_publisher(
        &self,
        actor_id: u32,
    ) -> Result<TransitionPublisher, uavnes_wire::WireError> {
        TransitionPublisher::create(&self.node, &self.opts.run, actor_id, &self.opts.params)
    }

    fn refuse_remote(&mut self, i: usize, actor_id: u32, pid: u32, reason: RefuseReason) {
        self.say(format!(
            "refused actor {actor_id} (pid {pid}) of gateway {:?}: {reason}",
            self.hosts[i].name
        ));
        let msg = ControlMsg::from(Control::Refuse {
            actor_id,
            pid,
            reason,
            learner_fingerprint: self.opts.params.fingerprint,
        });
        let token = self.hosts[i].token;
        self.send_host(i, &Frame::Control { token, msg });
    }

    fn tell_learner(&mut self, c: Control) {
        if let Err(e) = self.control.send(c) {
            self.say(format!(
                "could not pass a remote actor's message to the learner: {e}"
            ));
        }
    }

    fn on_batch(&mut self, i: usize, header: TransitionHeader, rows: &[u8]) {
        let buffer = self.opts.params.subscriber_buffer;
        let row_len = self.opts.params.row_len;
        let Some(a) = self.hosts[i].actors.get_mut(&header.actor_id) else {
            return self.drop_frame(format!(
                "a batch of actor {} that has not joined through this gateway",
                header.actor_id
            ));
        };
        if header.row_len as usize != row_len {
            return self.drop_frame(format!(
                "a batch of rows of {} values (the run's are {row_len})",
                header.row_len
            ));
        }
        let queued = a
            .pending
            .iter()
            .filter(|p| matches!(p, Pending::Batch { .. }))
            .count();
        if queued >= buffer {
            return self.drop_frame(format!(
                "actor {}: a batch beyond its credit",
                header.actor_id
            ));
        }
        a.pending.push_back(Pending::Batch {
            header: Box::new(header),
            rows: rows.to_vec(),
        });
    }

    /// Replies of the learner addressed to remote actors go to their gateway.
    fn on_learner(&mut self) -> Result<(), HubError> {
        loop {
            let c = match self.control.receive()? {
                Recv::Empty => return Ok(()),
                Recv::Rejected(_) => continue,
                Recv::Msg(c) => c,
            };
            match c {
                Control::Accept { actor_id, pid, .. } => {
                    let Some((i, remote)) = self.remote_of(pid) else {
                        continue;
                    };
                    self.hosts[i].asking.retain(|&p| p != remote);
                    let msg = ControlMsg::from(c.with_pid(remote));
                    if let Some(a) = self.hosts[i].actors.get_mut(&actor_id) {
                        a.credits_due = 0;
                    }
                    let token = self.hosts[i].token;
                    self.send_host(i, &Frame::Control { token, msg });
                }
                Control::Refuse {
                    actor_id,
                    pid,
                    reason,
                    ..
                } => {
                    let Some((i, remote)) = self.remote_of(pid) else {
                        continue;
                    };
                    self.say(format!(
                        "refused actor {actor_id} (pid {remote}) of gateway {:?}: {reason}",
                        self.hosts[i].name
                    ));
                    self.hosts[i].asking.retain(|&p| p != remote);
                    if self.hosts[i]
                        .actors
                        .get(&actor_id)
                        .is_some_and(|a| a.remote_pid == remote)
                    {
                        self.hosts[i].actors.remove(&actor_id);
                    }
                    let msg = ControlMsg::from(c.with_pid(remote));
                    let token = self.hosts[i].token;
                    self.send_host(i, &Frame::Control { token, msg });
                }
                Control::Stop { actor_id } => {
                    if let Some(i) = self
                        .hosts
                        .iter()
                        .position(|h| h.actors.contains_key(&actor_id))
                    {
                        let token = self.hosts[i].token;
                        let msg = ControlMsg::from(Control::Stop { actor_id });
                        self.send_host(i, &Frame::Control { token, msg });
                    }
                }
                Control::Scale {
                    target_actors,
                    pid,
                    host,
                } if host != 0 => match self.hosts.iter().position(|h| h.index + 1 == host) {
                    Some(i) => {
                        let token = self.hosts[i].token;
                        self.send_host(
                            i,
                            &Frame::Control {
                                token,
                                msg: ControlMsg::from(c),
                            },
                        );
                    }
                    None => self.tell_learner(Control::ScaleAnswer {
                        pid,
                        target_actors,
                        accepted: false,
                    }),
                },
                Control::Shutdown => {
                    let mut buf = Vec::new();
                    Frame::Control {
                        token: self.run_token,
                        msg: ControlMsg::from(Control::Shutdown),
                    }
                    .encode(&mut buf);
                    self.put(&link::all_key(&self.opts.run), &buf);
                }
                _ => {}
            }
        }
    }

    /// The host and the actor's own pid behind a pid the hub made.
    fn remote_of(&self, pid: u32) -> Option<(usize, u32)> {
        if pid & 0x8000_0000 == 0 {
            return None;
        }
        let index = (pid >> 22) & 0xff;
        let remote = pid & 0x3f_ffff;
        let i = self.hosts.iter().position(|h| h.index == index)?;
        let h = &self.hosts[i];
        let known = h.asking.contains(&remote) || h.actors.values().any(|a| a.remote_pid == remote);
        known.then_some((i, remote))
    }

    /// Moves queued batches into the learner's shared memory while it has room; Leaves and
    /// deaths follow the batches before them.
    fn flush(&mut self) -> Result<(), HubError> {
        let mut leaves = Vec::new();
        for hi in 0..self.hosts.len() {
            let token = self.hosts[hi].token;
            let mut credits = Vec::new();
            let h = &mut self.hosts[hi];
            let mut gone = Vec::new();
            for (&id, a) in h.actors.iter_mut() {
                while let Some(front) = a.pending.front() {
                    match front {
                        Pending::Batch { header, rows } => {
                            let Some(p) = a.publisher.as_ref() else {
                                a.pending.pop_front();
                                continue;
                            };
                            if !p.has_space()? {
                                break;
                            }
                            let n_rows = header.rows as usize;
                            let loan = p.loan(n_rows)?;
                            let batch = loan.write_from_fn(|k| f32_at(rows, k));
                            let out = batch.send_relayed(header)?;
                            if out.delivered {
                                h.view.batches += 1;
                                h.view.rows += u64::from(header.rows);
                            }
                            a.credits_due += 1;
                            a.pending.pop_front();
                        }
                        Pending::Leave(m) => {
                            leaves.push(*m);
                            a.pending.pop_front();
                        }
                        Pending::Gone => {
                            a.pending.clear();
                            gone.push(id);
                        }
                    }
                }
                if a.credits_due > 0 {
                    credits.push((id, a.credits_due));
                    a.credits_due = 0;
                }
            }
            for id in gone {
                h.actors.remove(&id);
            }
            for (actor_id, batches) in credits {
                self.send_host(
                    hi,
                    &Frame::Credit {
                        token,
                        actor_id,
                        batches,
                    },
                );
            }
        }
        for m in leaves {
            self.tell_learner(m.decode().expect("encoded here"));
        }
        Ok(())
    }

    fn housekeeping(&mut self) {
        let now = Instant::now();
        if now >= self.next_ping {
            self.next_ping = now + self.opts.heartbeat;
            if !self.hosts.is_empty() {
                let mut buf = Vec::new();
                Frame::Ping {
                    token: self.run_token,
                    sent_ns: monotonic_ns(),
                }
                .encode(&mut buf);
                self.put(&link::all_key(&self.opts.run), &buf);
            }
        }
        let timeout = self.opts.peer_timeout;
        let mut k = 0;
        while k < self.hosts.len() {
            let h = &self.hosts[k];
            let lost = h.last_heard.elapsed() > timeout;
            let left = h.bye && h.actors.values().all(|a| a.pending.is_empty());
            if lost || left {
                let mut h = self.hosts.remove(k);
                let ids: Vec<u32> = h.actors.keys().copied().collect();
                h.view.state = if lost { "lost" } else { "left" }.into();
                if lost {
                    self.say(format!(
                        "gateway {:?} lost (nothing heard for {} ms); its actor(s) {ids:?} are gone",
                        h.name,
                        timeout.as_millis()
                    ));
                } else {
                    self.say(format!("gateway {:?} left", h.name));
                }
                self.finished.push(h.view.clone());
                // Dropping `h` drops its publishers: the learner retires those actors.
            } else {
                k += 1;
            }
        }
    }

    /// The hosts for `uavnes inspect`: connected ones first, then those that left or were lost.
    fn host_stats(&self) -> HostStats {
        let mut st = HostStats {
            frames_dropped: self.frames_dropped,
            gateways_refused: self.refused,
            ..HostStats::default()
        };
        let connected = self.hosts.iter().map(|h| {
            let mut v = h.view.clone();
            v.actors = h.actors.keys().copied().collect();
            v
        });
        let all: Vec<HostView> = connected
            .chain(self.finished.iter().rev().cloned())
            .collect();
        for (rec, v) in st.hosts.iter_mut().zip(&all) {
            rec.set_host(&v.host);
            rec.gateway_pid = v.gateway_pid;
            rec.index = v.index;
            rec.state = match v.state.as_str() {
                "connected" => 0,
                "left" => 1,
                _ => 2,
            };
            rec.actors = v
                .actors
                .iter()
                .filter(|&&a| a < 64)
                .fold(0u64, |m, &a| m | (1 << a));
            rec.batches = v.batches;
            rec.rows = v.rows;
            rec.bytes_in = v.bytes_in;
            rec.bytes_out = v.bytes_out;
            rec.rtt_us = v.rtt_us.unwrap_or(u64::MAX);
        }
        st.n_hosts = all.len().min(MAX_HOSTS_SHOWN) as u32;
        st
    }

    fn publish_view(&mut self) {
        let mut shared = self.shared.lock().expect("hub view");
        shared.frames_dropped = self.frames_dropped;
        shared.gateways_refused = self.refused;
        shared.messages.append(&mut self.messages);
        shared.hosts.clone_from(&self.finished);
        for h in &self.hosts {
            let mut v = h.view.clone();
            v.actors = h.actors.keys().copied().collect();
            shared.hosts.push(v);
        }
    }
}

/// Host names travel in key expressions: letters, digits, `-`, `_`, `.`, at most 64.
pub fn valid_host(h: &str) -> bool {
    !h.is_empty()
        && h.len() <= crate::frame::MAX_HOST_LEN
        && h.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}
