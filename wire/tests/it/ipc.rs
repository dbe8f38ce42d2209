//! Real iceoryx2 between threads (and one child process) for the services of `uavnes_wire`.
//!
//! Every test uses its own run id (pid + counter + time), so tests run in parallel without
//! seeing each other, and each ends by checking that no file with its run id is left under
//! /dev/shm or the iceoryx2 root.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::{BackpressureStrategy, LogLevel, set_log_level};
use uavnes_wire::{
    Control, ControlClient, ControlServer, EpisodeRecord, FORMAT_VERSION, HeaderError,
    LearnerStats, NodeRole, Recv, RefuseReason, RunId, StatsPublisher, StatsSubscriber,
    TransitionHeader, TransitionPublisher, TransitionSubscriber, WeightsPublisher,
    WeightsSubscriber, WireError, WireParams, create_node,
};

const FP: u64 = 0x00F0_0D00_CAFE_0001;
const CHILD_ENV: &str = "UAVNES_WIRE_TEST_CHILD_RUN";
const CHILD_ROLE_ENV: &str = "UAVNES_WIRE_TEST_CHILD_ROLE";

fn init() {
    set_log_level(LogLevel::Error);
}

/// A fresh run id; if the test panics, whatever the run left behind is removed when this
/// drops (declared first in each test, it drops after the test's nodes).
struct TestRun(RunId);

impl std::ops::Deref for TestRun {
    type Target = RunId;
    fn deref(&self) -> &RunId {
        &self.0
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        if thread::panicking() {
            let _ = uavnes_wire::remove_run_files(&self.0);
        }
    }
}

fn run_id() -> TestRun {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let t = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .subsec_micros();
    TestRun(RunId::new(&format!("t{}-{}-{}", std::process::id(), n, t)).unwrap())
}

fn params(row_len: usize, buffer: usize) -> WireParams {
    WireParams {
        fingerprint: FP,
        max_actors: 4,
        row_len,
        max_batch_rows: 64,
        subscriber_buffer: buffer,
        send_timeout: Duration::from_secs(3),
        control_timeout: Duration::from_secs(1),
        liveness_check: Duration::from_millis(20),
    }
}

/// Exact small integers: every value of every batch is distinct and checkable.
fn value(actor: u32, seq: u64, k: usize) -> f32 {
    ((u64::from(actor) * 1_000_003 + seq * 8191 + k as u64) % 16_000_000) as f32
}

fn rows_of(seq: u64) -> usize {
    1 + (seq as usize * 7) % 64
}

/// On-CPU time of the calling thread (ns), from the scheduler.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// Independent of `uavnes_wire::run_files`: any path whose name contains the run id.
fn paths_with(dir: &Path, needle: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        if e.file_name().to_string_lossy().contains(needle) {
            out.push(e.path());
        }
        if depth > 0 && e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            paths_with(&e.path(), needle, depth - 1, out);
        }
    }
}

fn files_with_run_id(run: &RunId) -> Vec<PathBuf> {
    let mut out = Vec::new();
    paths_with(Path::new("/dev/shm"), run.as_str(), 0, &mut out);
    paths_with(Path::new("/tmp/iceoryx2"), run.as_str(), 4, &mut out);
    out
}

/// Call after every node of the run is dropped.
fn assert_run_clean(run: &RunId) {
    let left = uavnes_wire::run_files(run).unwrap();
    // A cleanly dropped run leaves only iceoryx2's 16-byte node counter segment.
    assert!(
        left.iter()
            .all(|p| p.to_string_lossy().ends_with(".global_mgmt")),
        "unexpected leftovers of {run}: {left:#?}"
    );
    uavnes_wire::remove_run_files(run).unwrap();
    let after = files_with_run_id(run);
    assert!(after.is_empty(), "files of {run} remain: {after:#?}");
}

// ---------------------------------------------------------------------------------------------

struct LearnerResult {
    counters: HashMap<u32, uavnes_wire::SubscriberCounters>,
    values_checked: u64,
    bad_values: u64,
}

/// A minimal learner: Join -> subscriber + Accept, round-robin receive (2 batches per actor per
/// round), stops when every expected actor left and its buffer is empty.
fn learner(run: RunId, p: WireParams, n_actors: usize) -> LearnerResult {
    let node = create_node(&run, NodeRole::Learner).unwrap();
    let ctl = ControlServer::open(&node, &run, &p).unwrap();
    let mut subs: Vec<TransitionSubscriber> = Vec::new();
    let mut left = 0usize;
    let mut values_checked = 0u64;
    let mut bad_values = 0u64;
    let deadline = Instant::now() + Duration::from_secs(8);
    loop {
        ctl.take_events().unwrap();
        loop {
            match ctl.receive().unwrap() {
                Recv::Empty => break,
                Recv::Msg(Control::Join {
                    actor_id,
                    fingerprint,
                    pid,
                }) => {
                    assert_eq!(fingerprint, FP);
                    subs.push(TransitionSubscriber::open(&node, &run, actor_id, &p).unwrap());
                    ctl.send(Control::Accept {
                        actor_id,
                        pid,
                        run_seed: 7,
                        generation: 0,
                    })
                    .unwrap();
                }
                Recv::Msg(Control::Leave { .. }) => left += 1,
                other => panic!("unexpected control message {other:?}"),
            }
        }
        let mut progressed = false;
        for s in &subs {
            s.take_events().unwrap();
            for _ in 0..2 {
                let r = s
                    .receive(|h, payload| {
                        let mut bad = 0;
                        for (k, &v) in payload.iter().enumerate() {
                            if v != value(h.actor_id, h.seq, k) {
                                bad += 1;
                            }
                        }
                        (payload.len() as u64, bad)
                    })
                    .unwrap();
                match r {
                    Recv::Empty => break,
                    Recv::Msg((n, bad)) => {
                        values_checked += n;
                        bad_values += bad;
                        progressed = true;
                    }
                    Recv::Rejected(e) => panic!("rejected a valid batch: {e}"),
                }
            }
        }
        if left == n_actors && subs.iter().all(|s| !s.has_samples().unwrap()) {
            break;
        }
        assert!(Instant::now() < deadline, "learner timed out");
        if !progressed {
            // Sleep on the control listener (wakes on Join / Leave); batches are polled.
            ctl.listener()
                .timed_wait(|_| {}, Duration::from_micros(500))
                .unwrap();
        }
    }
    LearnerResult {
        counters: subs.iter().map(|s| (s.actor_id(), s.counters())).collect(),
        values_checked,
        bad_values,
    }
}

fn actor(run: RunId, p: WireParams, id: u32, batches: u64) -> uavnes_wire::PublisherCounters {
    let node = create_node(&run, NodeRole::Actor(id)).unwrap();
    let ctl = ControlClient::open(&node, &run, &p).unwrap();
    let tx = TransitionPublisher::create(&node, &run, id, &p).unwrap();
    let accepted = ctl.join(id, FP, Duration::from_secs(3)).unwrap();
    assert_eq!((accepted.actor_id, accepted.run_seed), (id, 7));
    tx.wait_connected(Duration::from_secs(3)).unwrap();
    for seq in 0..batches {
        let rows = rows_of(seq);
        let mut loan = tx.loan(rows).unwrap();
        let row_len = loan.row_len();
        for r in 0..rows {
            for (c, slot) in loan.row_mut(r).iter_mut().enumerate() {
                slot.write(value(id, seq, r * row_len + c));
            }
        }
        // SAFETY: every row was written above.
        let batch = unsafe { loan.assume_init() };
        let mut episodes = Vec::new();
        if seq % 10 == 9 {
            episodes.push(EpisodeRecord {
                reward_per_step: 1.5,
                coverage: 0.25,
                uav_energy_j: 10.0,
                system_energy_j: 100.0,
                steps_with_sleeping_users: 3,
                ..Default::default()
            });
        }
        let out = batch.send(seq / 20, &episodes).unwrap();
        assert_eq!(out.episodes_sent, episodes.len());
        assert!(out.delivered, "batch {seq} of actor {id} not delivered");
        assert_eq!(out.seq, seq);
    }
    assert!(
        ctl.send(Control::Leave {
            actor_id: id,
            pid: std::process::id(),
            batches_delivered: batches,
            rows_delivered: tx.counters().delivered_rows,
            rows_undelivered: 0,
        })
        .unwrap()
    );
    tx.counters()
}

#[test]
fn two_actors_stream_every_row() {
    init();
    let run = run_id();
    let p = params(13, 4); // small buffer: the actors outrun the learner and back off
    let n: u64 = 150;
    let l = {
        let (run, p) = (run.clone(), p.clone());
        thread::spawn(move || learner(run, p, 2))
    };
    let actors: Vec<_> = (0..2u32)
        .map(|id| {
            let (run, p) = (run.clone(), p.clone());
            thread::spawn(move || actor(run, p, id, n))
        })
        .collect();
    let sent: Vec<_> = actors.into_iter().map(|a| a.join().unwrap()).collect();
    let res = l.join().unwrap();

    let expected_rows: u64 = (0..n).map(|s| rows_of(s) as u64).sum();
    assert_eq!(res.bad_values, 0);
    assert_eq!(res.values_checked, 2 * expected_rows * 13);
    for id in 0..2u32 {
        let c = res.counters[&id];
        let s = sent[id as usize];
        assert_eq!(c.batches, n, "actor {id}: {c:?}");
        assert_eq!(c.rows, expected_rows);
        assert_eq!(c.seq_gaps, 0, "actor {id}: {c:?}");
        assert_eq!(c.seq_regressions, 0);
        assert_eq!(c.rejected, 0);
        assert_eq!(c.last_seq, Some(n - 1));
        assert_eq!(c.last_policy_version, (n - 1) / 20);
        assert_eq!(c.episodes.episodes_finished, (n / 10) as u32);
        assert!((c.episodes.sum_reward_per_step - 1.5 * (n / 10) as f64).abs() < 1e-9);
        assert!((c.episodes.sum_coverage - 0.25 * (n / 10) as f64).abs() < 1e-9);
        assert_eq!(s.delivered_batches, n);
        assert_eq!(s.undelivered_batches, 0);
        eprintln!(
            "actor {id}: {} batches, {} rows, blocked sends {}, time in send {:.1} ms, worst batch age {:.2} ms",
            c.batches,
            c.rows,
            s.blocked_sends,
            s.send_wait_ns as f64 / 1e6,
            c.max_age_ns as f64 / 1e6
        );
    }
    assert_run_clean(&run);
}

#[test]
fn join_refused_on_fingerprint_mismatch_and_taken_id() {
    init();
    let run = run_id();
    let p = params(4, 2);
    let l = {
        let (run, p) = (run.clone(), p.clone());
        thread::spawn(move || {
            let node = create_node(&run, NodeRole::Learner).unwrap();
            let ctl = ControlServer::open(&node, &run, &p).unwrap();
            let mut taken = Vec::new();
            let mut answered = 0;
            let deadline = Instant::now() + Duration::from_secs(5);
            while answered < 3 {
                assert!(Instant::now() < deadline);
                match ctl.receive().unwrap() {
                    Recv::Msg(Control::Join {
                        actor_id,
                        fingerprint,
                        pid,
                    }) => {
                        let reply = if fingerprint != FP {
                            Control::Refuse {
                                actor_id,
                                pid,
                                reason: RefuseReason::FingerprintMismatch,
                                learner_fingerprint: FP,
                            }
                        } else if taken.contains(&actor_id) {
                            Control::Refuse {
                                actor_id,
                                pid,
                                reason: RefuseReason::IdTaken,
                                learner_fingerprint: FP,
                            }
                        } else {
                            taken.push(actor_id);
                            Control::Accept {
                                actor_id,
                                pid,
                                run_seed: 1,
                                generation: 0,
                            }
                        };
                        ctl.send(reply).unwrap();
                        answered += 1;
                    }
                    Recv::Msg(m) => panic!("unexpected {m:?}"),
                    Recv::Rejected(e) => panic!("{e}"),
                    Recv::Empty => {
                        ctl.listener()
                            .timed_wait(|_| {}, Duration::from_millis(5))
                            .unwrap();
                    }
                }
            }
        })
    };
    let node = create_node(&run, NodeRole::Actor(0)).unwrap();
    let a = ControlClient::open(&node, &run, &p).unwrap();
    a.join(0, FP, Duration::from_secs(3)).unwrap();
    let b = ControlClient::open(&node, &run, &p).unwrap();
    match b.join(1, FP ^ 1, Duration::from_secs(3)) {
        Err(WireError::Refused {
            actor_id: 1,
            reason: RefuseReason::FingerprintMismatch,
            learner_fingerprint: FP,
        }) => {}
        other => panic!("expected a fingerprint refusal, got {other:?}"),
    }
    let c = ControlClient::open(&node, &run, &p).unwrap();
    match c.join(0, FP, Duration::from_secs(3)) {
        Err(WireError::Refused {
            actor_id: 0,
            reason: RefuseReason::IdTaken,
            ..
        }) => {}
        other => panic!("expected an id-taken refusal, got {other:?}"),
    }
    l.join().unwrap();
    drop((a, b, c, node));
    assert_run_clean(&run);
}

#[test]
fn bad_headers_are_rejected_unread() {
    init();
    let run = run_id();
    let p = params(5, 4);
    let lnode = create_node(&run, NodeRole::Learner).unwrap();
    let anode = create_node(&run, NodeRole::Actor(1)).unwrap();
    let sub = TransitionSubscriber::open(&lnode, &run, 1, &p).unwrap();
    let none: [EpisodeRecord; 0] = [];

    // An actor built from another config: fingerprint mismatch.
    {
        let mut other = p.clone();
        other.fingerprint ^= 0xff;
        let tx = TransitionPublisher::create(&anode, &run, 1, &other).unwrap();
        tx.wait_connected(Duration::from_secs(2)).unwrap();
        assert!(tx.send_rows(&[1.0; 10], 0, &none).unwrap().delivered);
        match sub
            .receive(|_, _| panic!("payload of a bad batch was read"))
            .unwrap()
        {
            Recv::Rejected(HeaderError::Fingerprint { got, expected }) => {
                assert_eq!((got, expected), (FP ^ 0xff, FP));
            }
            other => panic!("{other:?}"),
        }
    }

    // Hand-made headers through a raw publisher on the same service.
    let svc = uavnes_wire::qos::open_transitions(&anode, &run, 1, &p).unwrap();
    let raw = svc
        .publisher_builder()
        .initial_max_slice_len(64 * 5)
        .create()
        .unwrap();
    let good = TransitionHeader {
        format_version: FORMAT_VERSION,
        actor_id: 1,
        rows: 2,
        row_len: 5,
        fingerprint: FP,
        ..Default::default()
    };
    let send = |h: TransitionHeader, len: usize| {
        let mut s = raw.loan_slice_uninit(len).unwrap();
        *s.user_header_mut() = h;
        s.write_from_fn(|i| i as f32).send().unwrap();
    };
    type Case = (TransitionHeader, usize, fn(&HeaderError) -> bool);
    let cases: Vec<Case> = vec![
        // Announces 1000 rows, carries 2: must not read past the payload.
        (TransitionHeader { rows: 1000, ..good }, 10, |e| {
            matches!(e, HeaderError::PayloadLen { rows: 1000, .. })
        }),
        // Rows and row length overflow u32 when multiplied.
        (
            TransitionHeader {
                rows: u32::MAX,
                row_len: 5,
                ..good
            },
            10,
            |e| matches!(e, HeaderError::PayloadLen { .. }),
        ),
        (
            TransitionHeader {
                row_len: 6,
                rows: 1,
                ..good
            },
            6,
            |e| matches!(e, HeaderError::RowLen { got: 6, .. }),
        ),
        (
            TransitionHeader {
                actor_id: 2,
                ..good
            },
            10,
            |e| {
                matches!(
                    e,
                    HeaderError::WrongActor {
                        got: 2,
                        expected: 1
                    }
                )
            },
        ),
        (
            TransitionHeader {
                actor_id: 99,
                ..good
            },
            10,
            |e| matches!(e, HeaderError::ActorId { got: 99, .. }),
        ),
        (
            TransitionHeader {
                format_version: FORMAT_VERSION + 1,
                ..good
            },
            10,
            |e| matches!(e, HeaderError::FormatVersion { .. }),
        ),
    ];
    for (h, len, want) in &cases {
        send(*h, *len);
        match sub
            .receive(|_, _| panic!("payload of a bad batch was read"))
            .unwrap()
        {
            Recv::Rejected(e) => assert!(want(&e), "{h:?} gave {e:?}"),
            other => panic!("{h:?} was not rejected: {other:?}"),
        }
    }
    send(TransitionHeader { seq: 0, ..good }, 10);
    let got = sub.receive(|h, p| (h.rows, p.to_vec())).unwrap();
    assert_eq!(
        got,
        Recv::Msg((2, (0..10).map(|i| i as f32).collect::<Vec<_>>()))
    );
    let c = sub.counters();
    assert_eq!((c.rejected, c.batches), (1 + cases.len() as u64, 1));

    drop((raw, svc, sub, anode, lnode));
    assert_run_clean(&run);
}

#[test]
fn weights_late_joiner_gets_the_current_version() {
    init();
    let run = run_id();
    let p = params(4, 2);
    const N: usize = 5000;
    let w = |v: u64, i: usize| (v * 100_000 + i as u64) as f32;
    enum Cmd {
        Publish(u64),
        Stop,
    }
    let (cmd_tx, cmd_rx) = mpsc::channel::<Cmd>();
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let l = {
        let (run, p) = (run.clone(), p.clone());
        thread::spawn(move || {
            let node = create_node(&run, NodeRole::Learner).unwrap();
            let wp = WeightsPublisher::create(&node, &run, &p, N).unwrap();
            for v in 1..=3u64 {
                let params: Vec<f32> = (0..N).map(|i| w(v, i)).collect();
                assert_eq!(wp.publish(v, &params, true).unwrap(), 0); // nobody listens yet
            }
            ready_tx.send(()).unwrap();
            loop {
                match cmd_rx.recv_timeout(Duration::from_millis(5)) {
                    Ok(Cmd::Publish(v)) => {
                        let loan = wp.loan().unwrap();
                        assert!(loan.write_from_fn(|i| w(v, i)).send(v, false).unwrap() >= 1);
                    }
                    Ok(Cmd::Stop) => break,
                    // The learner's periodic tick: history for late joiners.
                    Err(_) => wp.update_connections().unwrap(),
                }
            }
        })
    };
    ready_rx.recv().unwrap();
    let node = create_node(&run, NodeRole::Actor(0)).unwrap();
    let ws = WeightsSubscriber::open(&node, &run, &p, Some(N)).unwrap();
    let check = |h: &uavnes_wire::WeightsHeader, params: &[f32]| {
        let ok = params
            .iter()
            .enumerate()
            .all(|(i, &x)| x == w(h.version, i));
        // Versions 1-3 were published exploring, 4 not.
        assert_eq!(h.explore, u32::from(h.version < 4));
        (h.version, ok)
    };
    let first = ws
        .wait_for_version(1, Duration::from_secs(3), check)
        .unwrap();
    assert_eq!(
        first,
        (3, true),
        "a late joiner must get the newest weights"
    );
    cmd_tx.send(Cmd::Publish(4)).unwrap();
    let next = ws
        .wait_for_version(4, Duration::from_secs(3), check)
        .unwrap();
    assert_eq!(next, (4, true));
    assert_eq!(ws.version(), 4);
    cmd_tx.send(Cmd::Stop).unwrap();
    l.join().unwrap();
    drop((ws, node));
    assert_run_clean(&run);
}

#[test]
fn stats_reach_a_late_inspect() {
    init();
    let run = run_id();
    let p = params(4, 2);
    let lnode = create_node(&run, NodeRole::Learner).unwrap();
    let sp = StatsPublisher::create(&lnode, &run, &p).unwrap();
    for u in 1..=3 {
        let mut s = LearnerStats {
            learner_updates: u,
            ..Default::default()
        };
        s.actor_rows[15] = 7 * u;
        sp.publish(&s).unwrap();
    }
    let inode = create_node(&run, NodeRole::Inspect).unwrap();
    let ss = StatsSubscriber::open(&inode, &run, &p, None).unwrap();
    sp.update_connections().unwrap();
    match ss.latest().unwrap() {
        Recv::Msg(s) => {
            assert_eq!((s.learner_updates, s.actor_rows[15]), (3, 21));
            assert_eq!(s.fingerprint, FP);
        }
        other => panic!("{other:?}"),
    }
    assert!(ss.latest().unwrap().is_empty());
    drop((ss, inode, sp, lnode));
    assert_run_clean(&run);
}

/// The learner's subscriber is alive but does not receive (its rate limiter says no): the
/// actor's send waits, cheaply, for at most `send_timeout`, then discards (counted), and the
/// learner sees the discard as a sequence gap.
#[test]
fn stalled_learner_bounds_send_and_costs_little_cpu() {
    init();
    let run = run_id();
    let mut p = params(8, 2);
    p.send_timeout = Duration::from_millis(400);
    let lnode = create_node(&run, NodeRole::Learner).unwrap();
    let anode = create_node(&run, NodeRole::Actor(0)).unwrap();
    let sub = TransitionSubscriber::open(&lnode, &run, 0, &p).unwrap();
    let tx = TransitionPublisher::create(&anode, &run, 0, &p).unwrap();
    tx.wait_connected(Duration::from_secs(2)).unwrap();
    sub.update_connections().unwrap(); // the learner's side of the handshake (any wake does it)
    let none: [EpisodeRecord; 0] = [];
    let rows = vec![0.5f32; 8 * 4];
    for _ in 0..2 {
        assert!(tx.send_rows(&rows, 0, &none).unwrap().delivered); // fills the buffer of 2
    }
    let (cpu0, t0) = (thread_cpu_ns(), Instant::now());
    let out = tx.send_rows(&rows, 0, &none).unwrap();
    let (cpu, wall) = (thread_cpu_ns() - cpu0, t0.elapsed());
    assert!(!out.delivered);
    assert!(
        wall >= Duration::from_millis(400) && wall < Duration::from_millis(1500),
        "{wall:?}"
    );
    let c = tx.counters();
    assert_eq!((c.timeout_discards, c.dead_peer_discards), (1, 0));
    assert_eq!((c.blocked_sends, c.undelivered_batches), (1, 1));
    let frac = cpu as f64 / wall.as_nanos() as f64;
    eprintln!(
        "bounded handler: blocked {:.0} ms, thread CPU {:.1} ms ({:.1} %)",
        wall.as_secs_f64() * 1e3,
        cpu as f64 / 1e6,
        100.0 * frac
    );
    assert!(
        frac < 0.25,
        "blocked send used {:.0} % of a core",
        100.0 * frac
    );

    // The learner drains the two, the next batch shows the discarded one as a gap.
    for _ in 0..2 {
        assert!(matches!(sub.receive(|_, _| ()).unwrap(), Recv::Msg(())));
    }
    assert!(tx.send_rows(&rows, 0, &none).unwrap().delivered);
    assert!(matches!(
        sub.receive(|h, _| h.discarded_before).unwrap(),
        Recv::Msg(1)
    ));
    let sc = sub.counters();
    assert_eq!((sc.batches, sc.seq_gaps, sc.last_seq), (3, 1, Some(3)));

    // Reference: plain RetryUntilDelivered with a handler that only bounds the time (what
    // iceoryx2's AdaptiveWait does alone: 10 000 sched_yield, then 100 µs, then 10 ms sleeps).
    drop((tx, sub));
    let sub = TransitionSubscriber::open(&lnode, &run, 1, &p).unwrap();
    let svc = uavnes_wire::qos::open_transitions(&anode, &run, 1, &p).unwrap();
    let raw = svc
        .publisher_builder()
        .initial_max_slice_len(64 * 8)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .set_backpressure_handler(|info: &BackpressureInfo| {
            if info.elapsed_time > Duration::from_millis(300) {
                BackpressureAction::DiscardData
            } else {
                BackpressureAction::Retry
            }
        })
        .create()
        .unwrap();
    sub.update_connections().unwrap();
    let send = || {
        raw.loan_slice_uninit(8)
            .unwrap()
            .write_from_fn(|_| 0.0)
            .send()
            .unwrap()
    };
    assert_eq!(send() + send(), 2);
    let (cpu0, t0) = (thread_cpu_ns(), Instant::now());
    assert_eq!(send(), 0);
    let (cpu, wall) = (thread_cpu_ns() - cpu0, t0.elapsed());
    eprintln!(
        "plain RetryUntilDelivered: blocked {:.0} ms, thread CPU {:.1} ms ({:.1} %)",
        wall.as_secs_f64() * 1e3,
        cpu as f64 / 1e6,
        100.0 * cpu as f64 / wall.as_nanos() as f64
    );
    drop((raw, svc, sub, anode, lnode));
    assert_run_clean(&run);
}

/// iceoryx2 behaviour the handshake guards against: a subscriber that has not attached to a
/// new publisher (no `receive` / `update_connections` since the publisher appeared) lets the
/// buffer fill, and then samples are discarded at once (0 receivers) instead of waiting.
#[test]
fn unattached_subscriber_discards_instead_of_blocking() {
    init();
    let run = run_id();
    let p = params(8, 2);
    let lnode = create_node(&run, NodeRole::Learner).unwrap();
    let anode = create_node(&run, NodeRole::Actor(0)).unwrap();
    let sub = TransitionSubscriber::open(&lnode, &run, 0, &p).unwrap(); // before the publisher
    let tx = TransitionPublisher::create(&anode, &run, 0, &p).unwrap();
    tx.wait_connected(Duration::from_secs(2)).unwrap();
    let none: [EpisodeRecord; 0] = [];
    assert!(tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
    assert!(tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
    let t0 = Instant::now();
    assert!(!tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
    assert!(t0.elapsed() < Duration::from_millis(50));
    assert_eq!(
        tx.counters().blocked_sends,
        0,
        "no backpressure: a silent discard"
    );
    // Once attached, the buffered samples arrive and the lost one shows as a gap.
    for _ in 0..2 {
        assert!(matches!(sub.receive(|_, _| ()).unwrap(), Recv::Msg(())));
    }
    assert!(tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
    assert!(matches!(sub.receive(|_, _| ()).unwrap(), Recv::Msg(())));
    assert_eq!(sub.counters().seq_gaps, 1);
    drop((tx, sub, anode, lnode));
    assert_run_clean(&run);
}

/// A learner that dropped its subscriber cleanly: the send returns at once.
#[test]
fn vanished_subscriber_does_not_block() {
    init();
    let run = run_id();
    let p = params(8, 2);
    let anode = create_node(&run, NodeRole::Actor(0)).unwrap();
    let tx = TransitionPublisher::create(&anode, &run, 0, &p).unwrap();
    {
        let lnode = create_node(&run, NodeRole::Learner).unwrap();
        let _sub = TransitionSubscriber::open(&lnode, &run, 0, &p).unwrap();
        tx.wait_connected(Duration::from_secs(2)).unwrap();
        let none: [EpisodeRecord; 0] = [];
        for _ in 0..2 {
            assert!(tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
        }
    } // learner gone, its buffer still full
    let t0 = Instant::now();
    let out = tx.send_rows(&[1.0; 8], 0, &[]).unwrap();
    assert!(!out.delivered);
    assert!(
        t0.elapsed() < Duration::from_millis(200),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(tx.subscriber_count(), 0);
    drop((tx, anode));
    assert_run_clean(&run);
}

/// Child-process side of the SIGKILL tests (runs only when spawned by them): a learner that
/// holds back, or an actor that idles, until the parent SIGKILLs it.
#[test]
#[ignore = "child process of the SIGKILL tests"]
fn child_process() {
    let Ok(run) = std::env::var(CHILD_ENV) else {
        return;
    };
    init();
    let run = RunId::new(&run).unwrap();
    let p = params(8, 2);
    let ready = || {
        println!("CHILD_READY");
        std::io::Write::flush(&mut std::io::stdout()).unwrap();
    };
    let t0 = Instant::now();
    if std::env::var(CHILD_ROLE_ENV).as_deref() == Ok("actor") {
        let node = create_node(&run, NodeRole::Actor(2)).unwrap();
        let _ctl = ControlClient::open(&node, &run, &p).unwrap();
        let _tx = TransitionPublisher::create(&node, &run, 2, &p).unwrap();
        ready();
        thread::sleep(Duration::from_secs(30));
    } else {
        let node = create_node(&run, NodeRole::Learner).unwrap();
        let sub = TransitionSubscriber::open(&node, &run, 0, &p).unwrap();
        ready();
        // Never receives, but keeps its connections updated (as every wake of a real learner
        // does).
        while t0.elapsed() < Duration::from_secs(30) {
            sub.update_connections().unwrap();
            thread::sleep(Duration::from_millis(5));
        }
    }
}

/// Starts `child_process` in `role` and waits until it is ready.
fn spawn_child(run: &RunId, role: &str) -> std::process::Child {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "ipc::child_process",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, run.as_str())
        .env(CHILD_ROLE_ENV, role)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (ready_tx, ready_rx) = mpsc::channel();
    thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains("CHILD_READY") {
                let _ = ready_tx.send(());
            }
        }
    });
    if ready_rx.recv_timeout(Duration::from_secs(5)).is_err() {
        let _ = child.kill();
        panic!("child {role} did not start");
    }
    child
}

/// A SIGKILLed learner (a real process): the blocked send notices the dead node within one
/// liveness check, long before its timeout.
#[test]
fn killed_learner_does_not_hang_the_actor() {
    init();
    let run = run_id();
    let mut p = params(8, 2);
    p.send_timeout = Duration::from_secs(5);
    // Protocol order (as with Join -> Accept): the actor's publisher exists before the
    // learner opens its subscriber, so the subscriber attaches when it is opened.
    let anode = create_node(&run, NodeRole::Actor(0)).unwrap();
    let tx = TransitionPublisher::create(&anode, &run, 0, &p).unwrap();
    let mut child = spawn_child(&run, "learner");
    tx.wait_connected(Duration::from_secs(2)).unwrap();
    let none: [EpisodeRecord; 0] = [];
    for _ in 0..2 {
        assert!(tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
    }
    // t0 before the killer starts its 150 ms: a send that waited for the kill has waited that
    // long (taken after the spawn, t0 could trail the killer's sleep by a little).
    let t0 = Instant::now();
    let killer = thread::spawn(move || {
        thread::sleep(Duration::from_millis(150));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
    });
    let out = tx.send_rows(&[1.0; 8], 0, &none).unwrap();
    let waited = t0.elapsed();
    killer.join().unwrap();
    assert!(!out.delivered);
    assert!(
        waited >= Duration::from_millis(150) && waited < Duration::from_millis(1500),
        "send waited {waited:?} (timeout 5 s)"
    );
    assert_eq!(tx.counters().dead_peer_discards, 1);
    eprintln!(
        "SIGKILLed learner noticed after {:.0} ms",
        waited.as_secs_f64() * 1e3
    );

    // The dead node is found and its resources removed when somebody looks.
    let nodes = uavnes_wire::run_nodes(&run).unwrap();
    assert!(nodes.iter().any(|n| n.state == "dead"), "{nodes:?}");
    assert_eq!(uavnes_wire::cleanup_dead(&anode).cleanups, 1);
    assert!(
        uavnes_wire::run_nodes(&run)
            .unwrap()
            .iter()
            .all(|n| n.state == "alive")
    );
    assert_eq!(tx.subscriber_count(), 0);
    let t0 = Instant::now();
    assert!(!tx.send_rows(&[1.0; 8], 0, &none).unwrap().delivered);
    assert!(t0.elapsed() < Duration::from_millis(100));
    drop((tx, anode));
    assert_run_clean(&run);
}

/// A SIGKILLed actor: once somebody runs the dead-node cleanup, the learner's listeners get
/// `NOTIFIER_DEAD` and the actor's publisher is gone from its service.
#[test]
fn killed_actor_is_reported_dead() {
    init();
    let run = run_id();
    let p = params(8, 2);
    let node = create_node(&run, NodeRole::Learner).unwrap();
    let ctl = ControlServer::open(&node, &run, &p).unwrap();
    let mut child = spawn_child(&run, "actor");
    let sub = TransitionSubscriber::open(&node, &run, 2, &p).unwrap();
    assert_eq!(sub.publisher_count(), 1);
    assert!(
        ctl.take_events().unwrap().created >= 1,
        "notifier_created_event"
    );
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert_eq!(sub.take_events().unwrap().dead, 0, "nobody looked yet");
    assert_eq!(uavnes_wire::cleanup_dead(&node).cleanups, 1);
    assert!(
        ctl.take_events().unwrap().dead >= 1,
        "control: notifier_dead_event"
    );
    assert!(
        sub.take_events().unwrap().dead >= 1,
        "transitions: notifier_dead_event"
    );
    assert_eq!(sub.publisher_count(), 0);
    drop((sub, ctl, node));
    assert_run_clean(&run);
}

#[test]
fn run_files_refuses_while_the_run_is_alive() {
    init();
    let run = run_id();
    let node = create_node(&run, NodeRole::Learner).unwrap();
    assert!(matches!(
        uavnes_wire::remove_run_files(&run),
        Err(WireError::RunInUse { alive: 1, .. })
    ));
    assert!(!uavnes_wire::run_files(&run).unwrap().is_empty());
    // Other runs are invisible to this run's node listing.
    let other = run_id();
    assert!(uavnes_wire::run_nodes(&other).unwrap().is_empty());
    drop(node);
    assert_run_clean(&run);
}
