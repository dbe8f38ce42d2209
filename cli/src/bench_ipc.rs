//! `uavnes bench ipc`: the transitions path measured against what a user would otherwise write.
//!
//! Every transport carries the same workload: `actors` producer threads each fill batches of
//! `rows` rows of the run's row length (every value written, as a rollout does) as fast as the
//! transport takes them, and one consumer thread (the learner) copies every batch into a ring
//! of replay size (the learner's one copy). Measured per transport, in the same process run:
//!
//! - **iceoryx2**: the real wire layer (`TransitionPublisher` loans shared memory, the rows are
//!   written in place, `send`; `TransitionSubscriber` per actor, read round-robin, waiting on
//!   a WaitSet when empty), threads with a node each;
//! - **unix socket**: one `UnixStream` pair per actor, a length-prefixed little-endian
//!   serialisation (header + f32 values), the consumer polls the sockets and deserialises
//!   straight into the ring;
//! - **crossbeam channel**: the batch `Vec<f32>` moves through a bounded channel (buffers are
//!   recycled), in process: the upper bound for anything that crosses threads;
//! - **zenoh**: what crosses hosts (the gateway's path): one client session per actor over
//!   loopback TCP to a listening consumer session, the same serialisation as the socket,
//!   reliable with blocking congestion control; CPU per row counts the whole process, since
//!   Zenoh's runtime threads do the transport's work;
//! - **memcpy**: one thread copying a prepared batch into the ring: the bandwidth reference.
//!
//! Latency is from the loan (the producer starts writing the batch) to the end of the
//! consumer's copy; the loan time travels in the first two values of the batch. The unloaded
//! latency (one batch every 2 ms) is also reported from `send` to the consumer's receive.

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, bounded};
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder, ipc};
use uavnes_wire::{
    NodeRole, Recv, RunId, TransitionPublisher, TransitionSubscriber, WeightsPublisher,
    WeightsSubscriber, WireParams, monotonic_ns,
};

/// One measured configuration.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Throughput {
    pub transport: &'static str,
    pub actors: usize,
    pub batch_rows: usize,
    pub rows_per_s: f64,
    pub gb_per_s: f64,
    /// Loan (start of writing) -> end of the consumer's copy.
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    /// Slowest actor's rows/s over the mean actor's (fairness; 1 = perfectly fair).
    pub min_actor_share: f64,
    pub batches: u64,
    /// Batches lost or out of order over all rounds (sequence gaps; must be 0).
    pub lost: u64,
    /// memcpy of the same batches into the ring, median of the same rounds.
    pub memcpy_gb_per_s: f64,
    /// CPU time of producers and consumer per row moved (what the transport costs a machine
    /// whose cores are busy with environments and updates).
    pub cpu_ns_per_row: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Unloaded {
    pub transport: &'static str,
    pub batch_rows: usize,
    /// `send` -> the consumer has the batch (before the copy).
    pub send_to_receive_p50_us: f64,
    pub send_to_receive_p99_us: f64,
    /// Loan -> end of the consumer's copy.
    pub loan_to_copy_p50_us: f64,
    pub loan_to_copy_p99_us: f64,
    pub batches: usize,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct WeightsLatency {
    pub actors: usize,
    pub n_params: usize,
    /// Publish -> an actor has copied the weights into its networks.
    pub p50_us: f64,
    pub p99_us: f64,
    /// Publish -> the last actor has them.
    pub all_p50_us: f64,
    pub all_p99_us: f64,
    pub broadcasts: usize,
}

#[derive(Debug, Clone)]
pub struct BenchSpec {
    pub row_len: usize,
    pub ring_rows: usize,
    pub actors: Vec<usize>,
    pub batch_rows: Vec<usize>,
    pub seconds: f64,
    /// Rounds the measurement time is split into (transports interleaved per round).
    pub rounds: usize,
    /// Which of "iceoryx2", "socket", "channel" to measure.
    pub transports: Vec<String>,
    pub subscriber_buffer: usize,
    pub n_params: usize,
    pub fingerprint: u64,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let i = ((v.len() - 1) as f64 * p).round() as usize;
    v[i.min(v.len() - 1)]
}

/// The loan time in the first two values of a batch (bit patterns, exact).
fn stamp(t: u64) -> [f32; 2] {
    [f32::from_bits(t as u32), f32::from_bits((t >> 32) as u32)]
}

fn unstamp(v: &[f32]) -> u64 {
    u64::from(v[0].to_bits()) | (u64::from(v[1].to_bits()) << 32)
}

/// The producers' "rollout": every value of the batch written (a memset-speed fill, so the
/// producers outpace the consumer's copy and the transport is what is measured).
fn fill(p: &mut [std::mem::MaybeUninit<f32>], seq: u64) {
    let v = seq as f32;
    for x in p {
        x.write(v);
    }
}

/// The learner's replay ring: whole batches copied in at a moving position.
struct Ring {
    data: Vec<f32>,
    at: usize,
}

impl Ring {
    fn new(rows: usize, row_len: usize) -> Ring {
        let mut data = vec![0f32; rows * row_len];
        // Touch every page now, as a long-running learner's ring is.
        data.iter_mut().step_by(1024).for_each(|x| *x = 1.0);
        Ring { data, at: 0 }
    }
    fn push(&mut self, rows: &[f32]) {
        if self.at + rows.len() > self.data.len() {
            self.at = 0;
        }
        self.data[self.at..self.at + rows.len()].copy_from_slice(rows);
        self.at += rows.len();
    }
    /// Deserialises little-endian f32 straight into the ring.
    fn push_le(&mut self, bytes: &[u8]) {
        let n = bytes.len() / 4;
        if self.at + n > self.data.len() {
            self.at = 0;
        }
        for (d, c) in self.data[self.at..self.at + n]
            .iter_mut()
            .zip(bytes.chunks_exact(4))
        {
            *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        self.at += n;
    }
}

struct Tally {
    start: Instant,
    /// CPU time of every thread of the transport over the window.
    cpu_ns: u64,
    per_actor: Vec<u64>,
    lat_us: Vec<f64>,
    batches: u64,
}

impl Tally {
    fn new(actors: usize) -> Tally {
        Tally {
            start: Instant::now(),
            cpu_ns: 0,
            per_actor: vec![0; actors],
            lat_us: Vec::with_capacity(1 << 16),
            batches: 0,
        }
    }
    fn add(&mut self, actor: usize, rows: usize, loan_ns: u64) {
        self.per_actor[actor] += rows as u64;
        self.batches += 1;
        if self.lat_us.len() < 1 << 20 {
            self.lat_us
                .push(monotonic_ns().saturating_sub(loan_ns) as f64 / 1e3);
        }
    }
    fn finish(
        mut self,
        transport: &'static str,
        batch_rows: usize,
        row_len: usize,
        lost: u64,
    ) -> Throughput {
        let dt = self.start.elapsed().as_secs_f64();
        let rows: u64 = self.per_actor.iter().sum();
        let cpu_ns_per_row = self.cpu_ns as f64 / rows.max(1) as f64;
        let mean = rows as f64 / self.per_actor.len() as f64;
        let min = *self.per_actor.iter().min().unwrap_or(&0) as f64;
        Throughput {
            transport,
            actors: self.per_actor.len(),
            batch_rows,
            rows_per_s: rows as f64 / dt,
            gb_per_s: rows as f64 * row_len as f64 * 4.0 / dt / 1e9,
            latency_p50_us: percentile(&mut self.lat_us, 0.5),
            latency_p99_us: percentile(&mut self.lat_us, 0.99),
            min_actor_share: if mean > 0.0 { min / mean } else { 0.0 },
            batches: self.batches,
            lost,
            memcpy_gb_per_s: f64::NAN,
            cpu_ns_per_row,
        }
    }
}

/// CPU time on `clock`, ns.
fn cpu_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time of the calling thread, ns.
fn thread_cpu_ns() -> u64 {
    cpu_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// The measured window, opened and closed by the consumer; producers sample their own CPU time
/// at both edges, so the CPU cost per row covers both ends of the transport.
#[derive(Default)]
struct Window {
    open: AtomicBool,
    closed: AtomicBool,
}

#[derive(Default)]
struct CpuSampler {
    start: Option<u64>,
    end: Option<u64>,
}

impl CpuSampler {
    fn tick(&mut self, w: &Window) {
        if self.start.is_none() && w.open.load(Ordering::Relaxed) {
            self.start = Some(thread_cpu_ns());
        }
        if self.start.is_some() && self.end.is_none() && w.closed.load(Ordering::Relaxed) {
            self.end = Some(thread_cpu_ns());
        }
    }
    fn total(&self) -> u64 {
        match (self.start, self.end) {
            (Some(a), Some(b)) => b.saturating_sub(a),
            (Some(a), None) => thread_cpu_ns().saturating_sub(a),
            _ => 0,
        }
    }
}

fn bench_run_id(tag: &str) -> RunId {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .subsec_micros();
    RunId::new(&format!("b{tag}{}-{t}", std::process::id())).expect("valid bench run id")
}

fn wire_params(spec: &BenchSpec, batch_rows: usize, actors: usize) -> WireParams {
    WireParams {
        fingerprint: spec.fingerprint,
        max_actors: actors.max(1),
        row_len: spec.row_len,
        max_batch_rows: batch_rows,
        subscriber_buffer: spec.subscriber_buffer,
        send_timeout: Duration::from_secs(10),
        control_timeout: Duration::from_secs(2),
        liveness_check: Duration::from_millis(100),
    }
}

/// iceoryx2: actor threads publish, the consumer reads round-robin and copies into the ring.
/// `period`: Some(d) = one batch every d per actor (unloaded), None = as fast as possible.
fn iox(
    spec: &BenchSpec,
    actors: usize,
    batch_rows: usize,
    duration: Duration,
    period: Option<Duration>,
    ring: &mut Ring,
) -> anyhow::Result<(Tally, u64, Vec<f64>)> {
    let run = bench_run_id("i");
    let p = wire_params(spec, batch_rows, actors);
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicU64::new(0));
    let window = Arc::new(Window::default());
    let node =
        uavnes_wire::create_node_with(&run, NodeRole::Learner, SignalHandlingMode::Disabled)?;
    let mut producers = Vec::new();
    for id in 0..actors as u32 {
        let (run, p, stop, ready, window) = (
            run.clone(),
            p.clone(),
            stop.clone(),
            ready.clone(),
            window.clone(),
        );
        producers.push(thread::spawn(move || -> anyhow::Result<u64> {
            let mut cpu = CpuSampler::default();
            let node = uavnes_wire::create_node_with(
                &run,
                NodeRole::Actor(id),
                SignalHandlingMode::Disabled,
            )?;
            let tx = TransitionPublisher::create(&node, &run, id, &p)?;
            ready.fetch_add(1, Ordering::SeqCst);
            tx.wait_connected(Duration::from_secs(5))?;
            let mut seq = 0u64;
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                pace(period, &mut next);
                let s = stamp(monotonic_ns());
                let mut loan = tx.loan(batch_rows)?;
                let p = loan.payload_mut();
                fill(p, seq);
                p[0].write(s[0]);
                p[1].write(s[1]);
                // SAFETY: `fill` wrote every value.
                let batch = unsafe { loan.assume_init() };
                batch.send(0, &[])?;
                seq += 1;
                cpu.tick(&window);
            }
            Ok(cpu.total())
        }));
    }
    while ready.load(Ordering::SeqCst) < actors as u64 {
        thread::sleep(Duration::from_millis(1));
    }
    let subs: Vec<TransitionSubscriber> = (0..actors as u32)
        .map(|id| TransitionSubscriber::open(&node, &run, id, &p))
        .collect::<Result<_, _>>()?;
    let ws = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("WaitSet: {e:?}"))?;
    let guards = subs
        .iter()
        .map(|s| ws.attach_notification(s.listener()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!("WaitSet attach: {e:?}"))?;
    // Warm-up: connections established, first pages touched.
    let warm = Instant::now() + Duration::from_millis(200);
    let mut send_lat: Vec<f64> = Vec::new();
    let mut tally = Tally::new(actors);
    let mut warming = true;
    let end_at = Instant::now() + Duration::from_millis(200) + duration;
    let mut rr = 0;
    let mut cpu0 = 0;
    loop {
        let now = Instant::now();
        if warming && now >= warm {
            warming = false;
            tally = Tally::new(actors);
            send_lat.clear();
            window.open.store(true, Ordering::Relaxed);
            cpu0 = thread_cpu_ns();
        }
        if now >= end_at {
            break;
        }
        let mut got = false;
        for k in 0..actors {
            let i = (rr + k) % actors;
            let s = &subs[i];
            s.take_events()?;
            let r = s.receive(|h, rows| {
                let recv = monotonic_ns();
                ring.push(rows);
                (
                    unstamp(rows),
                    rows.len() / spec.row_len,
                    recv.saturating_sub(h.send_time_ns),
                )
            })?;
            if let Recv::Msg((loan, n, sl)) = r {
                tally.add(i, n, loan);
                if period.is_some() {
                    send_lat.push(sl as f64 / 1e3);
                }
                got = true;
            }
        }
        rr = (rr + 1) % actors;
        if !got {
            ws.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Stop,
                Duration::from_millis(10),
            )
            .map_err(|e| anyhow::anyhow!("WaitSet: {e:?}"))?;
        }
    }
    window.closed.store(true, Ordering::Relaxed);
    tally.cpu_ns = thread_cpu_ns().saturating_sub(cpu0);
    let lost: u64 = subs.iter().map(|s| s.counters().seq_gaps).sum();
    stop.store(true, Ordering::SeqCst);
    drop(guards);
    // Let blocked producers finish: keep draining until they are gone.
    let mut handles = producers;
    while handles.iter().any(|h| !h.is_finished()) {
        for s in &subs {
            let _ = s.receive(|_, _| ());
        }
        thread::sleep(Duration::from_micros(200));
    }
    for h in handles.drain(..) {
        tally.cpu_ns += h
            .join()
            .map_err(|_| anyhow::anyhow!("producer panicked"))??;
    }
    drop(subs);
    drop(ws);
    drop(node);
    uavnes_wire::run::remove_run_files_if_last(&run, Duration::from_secs(1));
    Ok((tally, lost, send_lat))
}

const UDS_HEADER: usize = 4 + 8 + 4 + 8 + 8;

/// Unloaded runs: sleeps until `next`, then moves it on by one period (`None`: as fast as
/// possible).
fn pace(period: Option<Duration>, next: &mut Instant) {
    if let Some(d) = period {
        let now = Instant::now();
        if now < *next {
            thread::sleep(*next - now);
        }
        *next += d;
    }
}

/// Fills `rows` as a rollout would (the loan time stamped into the first two values) and
/// appends the batch to `buf` the way a serialising transport must: header (actor, sequence
/// number, rows, policy version, send time), then the values, all little-endian.
fn serialise_batch(buf: &mut Vec<u8>, rows: &mut [f32], id: u32, seq: u64, batch_rows: usize) {
    let s = stamp(monotonic_ns());
    rows.fill(seq as f32);
    rows[0] = s[0];
    rows[1] = s[1];
    buf.extend_from_slice(&id.to_le_bytes());
    buf.extend_from_slice(&seq.to_le_bytes());
    buf.extend_from_slice(&(batch_rows as u32).to_le_bytes());
    buf.extend_from_slice(&0u64.to_le_bytes()); // policy version
    buf.extend_from_slice(&monotonic_ns().to_le_bytes());
    let at = buf.len();
    buf.resize(at + 4 * rows.len(), 0);
    for (dst, x) in buf[at..].chunks_exact_mut(4).zip(rows.iter()) {
        dst.copy_from_slice(&x.to_le_bytes());
    }
}

/// What the consumer reads back from a serialised batch: (actor, seq, send time, values).
fn deserialise_header(msg: &[u8]) -> (u32, u64, u64, &[u8]) {
    let id = u32::from_le_bytes(msg[0..4].try_into().expect("4 bytes"));
    let seq = u64::from_le_bytes(msg[4..12].try_into().expect("8 bytes"));
    let sent = u64::from_le_bytes(msg[24..32].try_into().expect("8 bytes"));
    (id, seq, sent, &msg[UDS_HEADER..])
}

/// The loan time the producer stamped into the first two values.
fn loan_time_le(body: &[u8]) -> u64 {
    u64::from(u32::from_le_bytes(body[0..4].try_into().expect("4")))
        | (u64::from(u32::from_le_bytes(body[4..8].try_into().expect("4"))) << 32)
}

/// The consumer's side of a serialising transport (socket, Zenoh): the warm-up, the measured
/// window, sequence checks and the copy into the ring.
struct Deserialiser {
    tally: Tally,
    send_lat: Vec<f64>,
    next_seq: Vec<u64>,
    lost: u64,
    warm: Instant,
    end_at: Instant,
    warming: bool,
    unloaded: bool,
    row_len: usize,
    cpu: fn() -> u64,
    cpu0: u64,
}

/// Where the measurement stands.
#[derive(PartialEq)]
enum Phase {
    /// The window just opened (producers start counting their CPU).
    Opened,
    Running,
    Done,
}

impl Deserialiser {
    fn new(
        actors: usize,
        row_len: usize,
        warmup: Duration,
        duration: Duration,
        unloaded: bool,
        cpu: fn() -> u64,
    ) -> Deserialiser {
        let warm = Instant::now() + warmup;
        Deserialiser {
            tally: Tally::new(actors),
            send_lat: Vec::new(),
            next_seq: vec![0; actors],
            lost: 0,
            warm,
            end_at: warm + duration,
            warming: true,
            unloaded,
            row_len,
            cpu,
            cpu0: 0,
        }
    }

    fn phase(&mut self) -> Phase {
        let now = Instant::now();
        if self.warming && now >= self.warm {
            self.warming = false;
            self.tally = Tally::new(self.next_seq.len());
            self.send_lat.clear();
            self.cpu0 = (self.cpu)();
            return Phase::Opened;
        }
        if now >= self.end_at {
            Phase::Done
        } else {
            Phase::Running
        }
    }

    /// One serialised batch of actor `i`, received at `recv` (ns).
    fn take(&mut self, i: usize, msg: &[u8], recv: u64, ring: &mut Ring) {
        let (_, seq, sent, body) = deserialise_header(msg);
        if seq != self.next_seq[i] {
            self.lost += 1;
        }
        self.next_seq[i] = seq + 1;
        ring.push_le(body);
        self.tally
            .add(i, body.len() / 4 / self.row_len, loan_time_le(body));
        if self.unloaded {
            self.send_lat.push(recv.saturating_sub(sent) as f64 / 1e3);
        }
    }

    /// The tally, with the consumer's CPU over the window.
    fn finish(mut self) -> (Tally, u64, Vec<f64>) {
        self.tally.cpu_ns = (self.cpu)().saturating_sub(self.cpu0);
        (self.tally, self.lost, self.send_lat)
    }
}

/// CPU time of the whole process, ns (Zenoh moves data on its own runtime's threads).
fn process_cpu_ns() -> u64 {
    cpu_ns(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// Zenoh over loopback TCP, as a gateway relays: each actor thread has a client session of
/// its own (a remote host), the consumer a listening one; reliable, blocking congestion
/// control (what the gateway uses). CPU per row is the whole process's (Zenoh's runtime
/// threads do the transport's work).
fn zenoh_tcp(
    spec: &BenchSpec,
    actors: usize,
    batch_rows: usize,
    duration: Duration,
    period: Option<Duration>,
    ring: &mut Ring,
) -> anyhow::Result<(Tally, u64, Vec<f64>)> {
    use zenoh::Wait;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let ep = uavnes_net::Endpoint::parse(&port.to_string())?;
    let lease = Duration::from_secs(10);
    let server = uavnes_net::link::listen(&ep, None, lease)?;
    let key = format!("uavnes-bench/{}/rows", bench_run_id("z"));
    let sub = server
        .declare_subscriber(&key)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh subscriber: {e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    let mut producers = Vec::new();
    let row_len = spec.row_len;
    for id in 0..actors as u32 {
        let session = uavnes_net::link::connect(&ep, None, Duration::from_secs(5), lease)?;
        let (stop, key) = (stop.clone(), key.clone());
        producers.push(thread::spawn(move || {
            let publisher = session
                .declare_publisher(key)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .expect("zenoh publisher");
            let mut rows = vec![0f32; batch_rows * row_len];
            let mut buf: Vec<u8> = Vec::with_capacity(UDS_HEADER + 4 * rows.len());
            let mut seq = 0u64;
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                pace(period, &mut next);
                buf.clear();
                serialise_batch(&mut buf, &mut rows, id, seq, batch_rows);
                if publisher.put(buf.clone()).wait().is_err() {
                    break;
                }
                seq += 1;
            }
            drop(publisher);
            let _ = session.close().wait();
        }));
    }
    let mut d = Deserialiser::new(
        actors,
        row_len,
        Duration::from_millis(300),
        duration,
        period.is_some(),
        process_cpu_ns,
    );
    while d.phase() != Phase::Done {
        let Some(sample) = sub
            .recv_timeout(Duration::from_millis(10))
            .map_err(|e| anyhow::anyhow!("zenoh receive: {e}"))?
        else {
            continue;
        };
        let recv = monotonic_ns();
        let bytes = sample.payload().to_bytes();
        let id = u32::from_le_bytes(bytes[0..4].try_into().expect("4 bytes")) as usize;
        d.take(id, &bytes, recv, ring);
    }
    let (tally, lost, send_lat) = d.finish();
    stop.store(true, Ordering::SeqCst);
    // Producers blocked in a put are freed by the subscriber going away.
    drop(sub);
    for h in producers {
        let _ = h.join();
    }
    let _ = server.close().wait();
    Ok((tally, lost, send_lat))
}

/// Unix-domain sockets with a length-prefixed little-endian serialisation.
fn uds(
    spec: &BenchSpec,
    actors: usize,
    batch_rows: usize,
    duration: Duration,
    period: Option<Duration>,
    ring: &mut Ring,
) -> anyhow::Result<(Tally, u64, Vec<f64>)> {
    let stop = Arc::new(AtomicBool::new(false));
    let window = Arc::new(Window::default());
    let mut readers = Vec::new();
    let mut producers = Vec::new();
    let row_len = spec.row_len;
    for id in 0..actors as u32 {
        let (mut w, r) = UnixStream::pair()?;
        readers.push(r);
        let (stop, window) = (stop.clone(), window.clone());
        producers.push(thread::spawn(move || {
            let mut cpu = CpuSampler::default();
            let n = batch_rows * row_len;
            let mut rows = vec![0f32; n];
            let mut buf: Vec<u8> = Vec::with_capacity(4 + UDS_HEADER + 4 * n);
            let mut seq = 0u64;
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                pace(period, &mut next);
                // Length, then the serialised batch.
                buf.clear();
                buf.extend_from_slice(&((UDS_HEADER + 4 * n) as u32).to_le_bytes());
                serialise_batch(&mut buf, &mut rows, id, seq, batch_rows);
                if w.write_all(&buf).is_err() {
                    break;
                }
                seq += 1;
                cpu.tick(&window);
            }
            cpu.total()
        }));
    }
    let mut fds: Vec<libc::pollfd> = readers
        .iter()
        .map(|r| libc::pollfd {
            fd: r.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let mut msg: Vec<u8> = Vec::new();
    let mut d = Deserialiser::new(
        actors,
        row_len,
        Duration::from_millis(200),
        duration,
        period.is_some(),
        thread_cpu_ns,
    );
    let mut rr = 0;
    loop {
        match d.phase() {
            Phase::Done => break,
            Phase::Opened => window.open.store(true, Ordering::Relaxed),
            Phase::Running => {}
        }
        // SAFETY: `fds` is a valid array of pollfd for the sockets we own.
        let n = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, 10) };
        if n <= 0 {
            continue;
        }
        for k in 0..actors {
            let i = (rr + k) % actors;
            if fds[i].revents & libc::POLLIN == 0 {
                continue;
            }
            let mut len = [0u8; 4];
            readers[i].read_exact(&mut len)?;
            msg.resize(u32::from_le_bytes(len) as usize, 0);
            readers[i].read_exact(&mut msg)?;
            d.take(i, &msg, monotonic_ns(), ring);
        }
        rr = (rr + 1) % actors;
    }
    window.closed.store(true, Ordering::Relaxed);
    let (mut tally, lost, send_lat) = d.finish();
    stop.store(true, Ordering::SeqCst);
    drop(readers); // producers' writes fail: they exit
    for h in producers {
        tally.cpu_ns += h.join().unwrap_or(0);
    }
    Ok((tally, lost, send_lat))
}

/// (actor, sequence number, rows) through the channel.
type ChannelBatch = (usize, u64, Vec<f32>);

/// Crossbeam channel in process: buffers recycled through a return channel.
fn channel(
    spec: &BenchSpec,
    actors: usize,
    batch_rows: usize,
    duration: Duration,
    ring: &mut Ring,
) -> anyhow::Result<(Tally, u64, Vec<f64>)> {
    let stop = Arc::new(AtomicBool::new(false));
    let window = Arc::new(Window::default());
    let (tx, rx): (Sender<ChannelBatch>, Receiver<ChannelBatch>) =
        bounded(spec.subscriber_buffer * actors);
    let mut returns = Vec::new();
    let mut producers = Vec::new();
    let row_len = spec.row_len;
    for id in 0..actors {
        let (back_tx, back_rx) = bounded::<Vec<f32>>(spec.subscriber_buffer + 2);
        for _ in 0..spec.subscriber_buffer + 2 {
            back_tx
                .send(vec![0f32; batch_rows * row_len])
                .expect("fresh channel");
        }
        returns.push(back_tx);
        let (tx, stop, window) = (tx.clone(), stop.clone(), window.clone());
        producers.push(thread::spawn(move || {
            let mut cpu = CpuSampler::default();
            let mut seq = 0u64;
            while !stop.load(Ordering::Relaxed) {
                cpu.tick(&window);
                let Ok(mut rows) = back_rx.recv_timeout(Duration::from_millis(50)) else {
                    continue;
                };
                let s = stamp(monotonic_ns());
                rows.fill(seq as f32);
                rows[0] = s[0];
                rows[1] = s[1];
                let mut item = (id, seq, rows);
                loop {
                    match tx.send_timeout(item, Duration::from_millis(50)) {
                        Ok(()) => break,
                        Err(crossbeam_channel::SendTimeoutError::Timeout(back)) => {
                            if stop.load(Ordering::Relaxed) {
                                return cpu.total();
                            }
                            item = back;
                        }
                        Err(_) => return cpu.total(),
                    }
                }
                seq += 1;
            }
            cpu.total()
        }));
    }
    drop(tx);
    let mut tally = Tally::new(actors);
    let warm = Instant::now() + Duration::from_millis(200);
    let mut warming = true;
    let end_at = warm + duration;
    let mut cpu0 = 0;
    loop {
        let now = Instant::now();
        if warming && now >= warm {
            warming = false;
            tally = Tally::new(actors);
            window.open.store(true, Ordering::Relaxed);
            cpu0 = thread_cpu_ns();
        }
        if now >= end_at {
            break;
        }
        let Ok((id, _seq, rows)) = rx.recv_timeout(Duration::from_millis(10)) else {
            continue;
        };
        let loan = unstamp(&rows);
        ring.push(&rows);
        tally.add(id, rows.len() / row_len, loan);
        let _ = returns[id].try_send(rows);
    }
    window.closed.store(true, Ordering::Relaxed);
    tally.cpu_ns = thread_cpu_ns().saturating_sub(cpu0);
    stop.store(true, Ordering::SeqCst);
    while producers.iter().any(|h| !h.is_finished()) {
        while let Ok((id, _, rows)) = rx.try_recv() {
            let _ = returns[id].try_send(rows);
        }
        thread::sleep(Duration::from_millis(1));
    }
    for h in producers {
        tally.cpu_ns += h.join().unwrap_or(0);
    }
    Ok((tally, 0, Vec::new()))
}

/// memcpy of a prepared batch into the ring, one thread: bytes per second.
fn memcpy(spec: &BenchSpec, batch_rows: usize, duration: Duration, ring: &mut Ring) -> f64 {
    let batch: Vec<f32> = (0..batch_rows * spec.row_len).map(|k| k as f32).collect();
    let start = Instant::now();
    let mut bytes = 0u64;
    while start.elapsed() < duration {
        for _ in 0..16 {
            ring.push(&batch);
            bytes += (batch.len() * 4) as u64;
        }
    }
    std::hint::black_box(&ring.data);
    bytes as f64 / start.elapsed().as_secs_f64()
}

/// Weights broadcast: the learner publishes `n_params` values, `actors` threads wait on their
/// listener, copy the weights into local memory, and report the time since publication.
fn weights(spec: &BenchSpec, actors: usize, broadcasts: usize) -> anyhow::Result<WeightsLatency> {
    let run = bench_run_id("w");
    let p = wire_params(spec, 1, actors);
    let node =
        uavnes_wire::create_node_with(&run, NodeRole::Learner, SignalHandlingMode::Disabled)?;
    let publisher = WeightsPublisher::create(&node, &run, &p, spec.n_params)?;
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicU64::new(0));
    let (lat_tx, lat_rx) = crossbeam_channel::unbounded::<(u64, u64)>();
    let mut handles = Vec::new();
    for id in 0..actors as u32 {
        let (run, p, stop, ready, lat_tx) = (
            run.clone(),
            p.clone(),
            stop.clone(),
            ready.clone(),
            lat_tx.clone(),
        );
        let n = spec.n_params;
        handles.push(thread::spawn(move || -> anyhow::Result<()> {
            let node = uavnes_wire::create_node_with(
                &run,
                NodeRole::Actor(id),
                SignalHandlingMode::Disabled,
            )?;
            let sub = WeightsSubscriber::open(&node, &run, &p, Some(n))?;
            let mut local = vec![0f32; n];
            ready.fetch_add(1, Ordering::SeqCst);
            while !stop.load(Ordering::Relaxed) {
                sub.listener()
                    .timed_wait(|_| {}, Duration::from_millis(20))
                    .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;
                if let Recv::Msg(t) = sub.receive_latest(|h, w| {
                    local.copy_from_slice(w);
                    (h.version, monotonic_ns())
                })? {
                    let _ = lat_tx.send(t);
                }
            }
            std::hint::black_box(&local);
            Ok(())
        }));
    }
    while ready.load(Ordering::SeqCst) < actors as u64 {
        thread::sleep(Duration::from_millis(1));
    }
    publisher.update_connections()?;
    thread::sleep(Duration::from_millis(50));
    while lat_rx.try_recv().is_ok() {}
    let params: Vec<f32> = (0..spec.n_params).map(|k| k as f32 * 1e-6).collect();
    let mut per = Vec::new();
    let mut all = Vec::new();
    for v in 1..=broadcasts as u64 {
        let t0 = monotonic_ns();
        publisher.publish(v + 1000, &params, true)?;
        let mut latest = 0u64;
        let mut got = 0;
        let deadline = Instant::now() + Duration::from_millis(500);
        while got < actors && Instant::now() < deadline {
            if let Ok((ver, t)) = lat_rx.recv_timeout(Duration::from_millis(50))
                && ver == v + 1000
            {
                got += 1;
                per.push(t.saturating_sub(t0) as f64 / 1e3);
                latest = latest.max(t.saturating_sub(t0));
            }
        }
        if got == actors {
            all.push(latest as f64 / 1e3);
        }
        thread::sleep(Duration::from_millis(5));
    }
    stop.store(true, Ordering::SeqCst);
    for h in handles {
        h.join()
            .map_err(|_| anyhow::anyhow!("weights reader panicked"))??;
    }
    drop(publisher);
    drop(node);
    uavnes_wire::run::remove_run_files_if_last(&run, Duration::from_secs(1));
    Ok(WeightsLatency {
        actors,
        n_params: spec.n_params,
        p50_us: percentile(&mut per, 0.5),
        p99_us: percentile(&mut per, 0.99),
        all_p50_us: percentile(&mut all.clone(), 0.5),
        all_p99_us: percentile(&mut all, 0.99),
        broadcasts: all.len(),
    })
}

/// Everything `uavnes bench ipc` measures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchResult {
    pub row_len: usize,
    pub ring_rows: usize,
    pub seconds: f64,
    pub rounds: usize,
    pub throughput: Vec<Throughput>,
    /// Per batch size: memcpy GB/s.
    pub memcpy_gb_per_s: Vec<(usize, f64)>,
    pub unloaded: Vec<Unloaded>,
    pub weights: Vec<WeightsLatency>,
}

/// Runs the whole bench; `progress` gets one line per finished measurement.
pub fn run(spec: &BenchSpec, mut progress: impl FnMut(&str)) -> anyhow::Result<BenchResult> {
    let d = Duration::from_secs_f64(spec.seconds);
    let mut ring = Ring::new(spec.ring_rows, spec.row_len);
    let mut out = BenchResult {
        row_len: spec.row_len,
        ring_rows: spec.ring_rows,
        seconds: spec.seconds,
        rounds: spec.rounds,
        throughput: Vec::new(),
        memcpy_gb_per_s: Vec::new(),
        unloaded: Vec::new(),
        weights: Vec::new(),
    };
    // The machine is shared: interleave the transports in rounds and keep each one's median
    // round, so a burst of foreign load hits all of them alike and the ratios stay fair.
    let rounds = spec.rounds.max(1);
    let slice = d.div_f64(rounds as f64);
    for &rows in &spec.batch_rows {
        let mut memcpys = Vec::new();
        for &actors in &spec.actors {
            let mut by: [Vec<Throughput>; 4] = Default::default();
            let mut mc = Vec::new();
            let on = |name: &str| spec.transports.iter().any(|t| t == name);
            for _ in 0..rounds {
                mc.push(memcpy(spec, rows, slice, &mut ring) / 1e9);
                if on("iceoryx2") {
                    let (t, lost, _) = iox(spec, actors, rows, slice, None, &mut ring)?;
                    by[0].push(t.finish("iceoryx2", rows, spec.row_len, lost));
                }
                if on("socket") {
                    let (t, lost, _) = uds(spec, actors, rows, slice, None, &mut ring)?;
                    by[1].push(t.finish("unix socket", rows, spec.row_len, lost));
                }
                if on("channel") {
                    let (t, lost, _) = channel(spec, actors, rows, slice, &mut ring)?;
                    by[2].push(t.finish("crossbeam", rows, spec.row_len, lost));
                }
                if on("zenoh") {
                    let (t, lost, _) = zenoh_tcp(spec, actors, rows, slice, None, &mut ring)?;
                    by[3].push(t.finish("zenoh", rows, spec.row_len, lost));
                }
            }
            let mc_median = percentile(&mut mc, 0.5);
            memcpys.extend(mc);
            let mut line =
                format!("{rows}-row batches, {actors} actor(s): memcpy {mc_median:.2} GB/s");
            for mut v in by.into_iter().filter(|v| !v.is_empty()) {
                let lost: u64 = v.iter().map(|t| t.lost).sum();
                v.sort_by(|a, b| a.rows_per_s.total_cmp(&b.rows_per_s));
                let mut m = v[v.len() / 2].clone();
                m.lost = lost;
                m.memcpy_gb_per_s = mc_median;
                line += &format!(", {} {:.0} rows/s", m.transport, m.rows_per_s);
                out.throughput.push(m);
            }
            progress(&line);
        }
        out.memcpy_gb_per_s
            .push((rows, percentile(&mut memcpys, 0.5)));
    }
    // Unloaded: one actor, one batch every 2 ms.
    let rows = *spec
        .batch_rows
        .iter()
        .find(|&&r| r == 64)
        .unwrap_or(&spec.batch_rows[0]);
    let period = Some(Duration::from_millis(2));
    for name in ["iceoryx2", "unix socket", "zenoh"] {
        if name == "zenoh" && !spec.transports.iter().any(|t| t == "zenoh") {
            continue;
        }
        let (mut t, _, mut sl) = match name {
            "iceoryx2" => iox(spec, 1, rows, d, period, &mut ring)?,
            "unix socket" => uds(spec, 1, rows, d, period, &mut ring)?,
            _ => zenoh_tcp(spec, 1, rows, d, period, &mut ring)?,
        };
        let u = Unloaded {
            transport: name,
            batch_rows: rows,
            send_to_receive_p50_us: percentile(&mut sl, 0.5),
            send_to_receive_p99_us: percentile(&mut sl, 0.99),
            loan_to_copy_p50_us: percentile(&mut t.lat_us, 0.5),
            loan_to_copy_p99_us: percentile(&mut t.lat_us, 0.99),
            batches: sl.len(),
        };
        progress(&format!(
            "unloaded {name}: send->receive p50 {:.1} us, p99 {:.1} us",
            u.send_to_receive_p50_us, u.send_to_receive_p99_us
        ));
        out.unloaded.push(u);
    }
    for &actors in &spec.actors {
        let w = weights(spec, actors, 100)?;
        progress(&format!(
            "weights to {actors} actor(s): p50 {:.1} us, all actors p50 {:.1} us",
            w.p50_us, w.all_p50_us
        ));
        out.weights.push(w);
    }
    Ok(out)
}
