//! A run across hosts, with real processes: a "remote host" is a gateway and its actors in an
//! iceoryx2 domain of their own (`--domain`: other file prefixes, another root path), so they
//! share no shared memory with the learner and reach it only through Zenoh on 127.0.0.1.
//! docs/distributed.md lists what each test guarantees.

use std::io::Write;
use std::time::Duration;

use crate::harness::*;

/// A TCP port nobody listens on right now (the kernel's pick, released at once).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A short domain name, unique to this process and call.
fn domain() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    format!("{:x}{n}", std::process::id() % 0xfffff)
}

/// Faster liveness than the default, so that the fault tests take seconds.
const FAST_PEERS: &[&str] = &[
    "--set",
    "ipc.peer_timeout_ms=1000",
    "--set",
    "ipc.heartbeat_ms=100",
];

struct Gateway {
    proc: Proc,
    domain: String,
}

/// `uavnes gateway` of `run` with actors `ids`, on a host of its own.
fn gateway(run: &Run, port: u16, key: &str, host: &str, ids: &str, extra: &[&str]) -> Gateway {
    let d = domain();
    let dir = run
        .dir
        .join(format!("gateway-{host}"))
        .display()
        .to_string();
    let connect = port.to_string();
    let config = run.config();
    let mut args = vec![
        "gateway",
        "--run",
        &run.id,
        "--connect",
        &connect,
        "--key-file",
        key,
        "--host",
        host,
        "--domain",
        &d,
        "--dir",
        &dir,
        "--config",
        &config,
    ];
    if !ids.is_empty() {
        args.extend(["--ids", ids]);
    }
    args.extend_from_slice(extra);
    Gateway {
        proc: Proc::spawn(&args),
        domain: d,
    }
}

fn key_of(run: &Run) -> String {
    run.dir.join("net.key").display().to_string()
}

/// Files of the run in a gateway's domain (shared memory and the domain's iceoryx2 root).
fn domain_files(run: &Run, domain: &str) -> Vec<String> {
    let prefix = format!("iox2_uavnes-{domain}.{}.", run.id);
    let mut out = Vec::new();
    for dir in ["/dev/shm".to_string(), format!("/tmp/iceoryx2-{domain}")] {
        let mut stack = vec![std::path::PathBuf::from(dir)];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(&prefix) {
                    out.push(e.path().display().to_string());
                } else if e.file_type().is_ok_and(|t| t.is_dir()) {
                    stack.push(e.path());
                }
            }
        }
    }
    out
}

fn listening(run: &Run, actors: u32, episodes: &str, port: u16, extra: &[&str]) -> Proc {
    let listen = port.to_string();
    let mut args = vec!["--listen", listen.as_str()];
    args.extend_from_slice(extra);
    let p = run.train(actors, episodes, &args);
    p.wait_line(Duration::from_secs(60), |l| {
        l.starts_with("listening for gateways")
    })
    .unwrap_or_else(|| panic!("the learner did not listen\n{}", p.transcript()));
    p
}

/// A free-running learner with one local actor, fast liveness, training until it is stopped.
fn free_running_listener(run: &Run, port: u16) -> Proc {
    let mut extra = vec!["--set", "train.lockstep=false"];
    extra.extend_from_slice(FAST_PEERS);
    listening(run, 1, LONG, port, &extra)
}

/// One local actor and a gateway with two: every row accounted for end to end, and in
/// lockstep the same weights, bit for bit, as the all-local run of the same seed and ids.
#[test]
fn remote_actors_train_the_all_local_run_bit_for_bit() {
    let remote = Run::new("net");
    let port = free_port();
    let mut learner = listening(&remote, 1, "40", port, &["--min-actors", "3"]);
    let mut gw = gateway(&remote, port, &key_of(&remote), "h1", "1,2", &[]);
    let status = learner
        .wait_exit(Duration::from_secs(240))
        .expect("learner ends");
    assert!(status.success(), "{}", learner.transcript());
    let gstatus = gw
        .proc
        .wait_exit(Duration::from_secs(30))
        .expect("gateway ends");
    assert!(gstatus.success(), "{}", gw.proc.transcript());
    let out = learner.stdout().join("\n");
    assert!(out.contains("gateway \"h1\""), "{out}");
    assert!(out.contains("every row accounted for"), "{out}");
    assert!(out.contains("shared memory cleaned up"), "{out}");
    let s = remote.summary();
    let sessions = s["ipc"]["actors"].as_array().unwrap();
    assert_eq!(sessions.len(), 3, "{s}");
    for a in sessions {
        assert_eq!(a["end"], "left", "{a}");
        assert_eq!(a["rows_accounted"], true, "{a}");
        assert_eq!(a["seq_gaps"], 0, "{a}");
        assert!(a["rows_received"].as_u64().unwrap() > 0, "{a}");
    }
    assert!(
        domain_files(&remote, &gw.domain).is_empty(),
        "{:?}",
        domain_files(&remote, &gw.domain)
    );
    let local = Run::new("loc");
    let mut l = local.train(3, "40", &[]);
    assert!(
        l.wait_exit(Duration::from_secs(240)).unwrap().success(),
        "{}",
        l.transcript()
    );
    let a = std::fs::read(remote.dir.join("checkpoint/model.safetensors")).unwrap();
    let b = std::fs::read(local.dir.join("checkpoint/model.safetensors")).unwrap();
    assert!(
        a == b,
        "the remote run's weights differ from the all-local run's"
    );
}

/// `scale --host` starts one more actor on a host and `inspect` shows the host with its actors;
/// a SIGKILLed remote actor is reported by its gateway; a SIGKILLed gateway is noticed within
/// `ipc.peer_timeout_ms`, training goes on with the local actor, and a gateway started again
/// under the same host name rejoins, its actor with the id's next generation.
#[test]
fn a_killed_gateway_is_noticed_and_a_new_one_rejoins() {
    let run = Run::new("gwk");
    let port = free_port();
    let mut learner = free_running_listener(&run, port);
    let joined_remote =
        |l: &str, n: usize| l.starts_with(&format!("actor {n} ")) && l.contains("joined");
    let gw = gateway(&run, port, &key_of(&run), "h1", "1,2", &["--actors", "1"]);
    learner
        .wait_line(Duration::from_secs(60), |l| joined_remote(l, 1))
        .unwrap_or_else(|| panic!("remote actor 1 did not join\n{}", learner.transcript()));
    // `scale --host` starts the host's second actor, through the learner and its hub.
    let mut scale = Proc::spawn(&["scale", "--run", &run.id, "--host", "h1", "--actors", "2"]);
    assert!(
        scale.wait_exit(Duration::from_secs(30)).unwrap().success(),
        "{}",
        scale.transcript()
    );
    assert!(
        scale
            .stdout()
            .join("\n")
            .contains("the gateway of host \"h1\""),
        "{}",
        scale.transcript()
    );
    learner
        .wait_line(Duration::from_secs(60), |l| joined_remote(l, 2))
        .unwrap_or_else(|| panic!("remote actor 2 did not join\n{}", learner.transcript()));
    let mut scale = Proc::spawn(&[
        "scale", "--run", &run.id, "--host", "nohost", "--actors", "2",
    ]);
    assert!(!scale.wait_exit(Duration::from_secs(30)).unwrap().success());
    assert!(
        scale
            .stderr()
            .join("\n")
            .contains("no connected host \"nohost\""),
        "{}",
        scale.transcript()
    );
    // `inspect` shows the host with its actors.
    let mut inspect = Proc::spawn(&["inspect", "--run", &run.id, "--json"]);
    assert!(
        inspect
            .wait_exit(Duration::from_secs(30))
            .unwrap()
            .success(),
        "{}",
        inspect.transcript()
    );
    let v: serde_json::Value = serde_json::from_str(&inspect.stdout().join("\n")).unwrap();
    let hosts = v["hosts"].as_array().unwrap();
    assert_eq!(hosts.len(), 1, "{v}");
    assert_eq!(hosts[0]["host"], "h1");
    assert_eq!(hosts[0]["state"], "connected");
    assert_eq!(hosts[0]["actors"], serde_json::json!([1, 2]));
    assert!(hosts[0]["rtt_ms"].as_f64().is_some(), "{v}");
    // A remote actor that dies is the gateway's to notice and report: SIGKILL actor 2 (its own
    // pid is the low 22 bits of the one the learner knows it by).
    let line = learner
        .wait_line(Duration::ZERO, |l| joined_remote(l, 2))
        .unwrap();
    let (_, relayed) = actor_of(&line).unwrap();
    assert_ne!(relayed & 0x8000_0000, 0, "{line}");
    signal(relayed & 0x3f_ffff, libc::SIGKILL);
    learner
        .wait_line(Duration::from_secs(10), |l| {
            l.starts_with("actor 2 ") && l.contains("is gone")
        })
        .unwrap_or_else(|| panic!("actor 2 not retired\n{}", learner.transcript()));
    assert!(
        gw.proc
            .stderr()
            .iter()
            .any(|l| l.contains("actor 2 (pid") && l.contains("died")),
        "{}",
        gw.proc.transcript()
    );
    gw.proc.signal(libc::SIGKILL);
    let lost = learner
        .wait_line(Duration::from_secs(10), |l| {
            l.contains("gateway \"h1\" lost")
        })
        .unwrap_or_else(|| panic!("the lost gateway was not noticed\n{}", learner.transcript()));
    assert!(lost.contains("[1]"), "{lost}");
    learner
        .wait_lines(1, Duration::from_secs(10), |l| {
            l.starts_with("actor 1 ") && l.contains("is gone")
        })
        .unwrap_or_else(|| panic!("actor 1 not retired\n{}", learner.transcript()));
    let mut again = gateway(&run, port, &key_of(&run), "h1", "1", &[]);
    learner
        .wait_lines(2, Duration::from_secs(60), |l| joined_remote(l, 1))
        .unwrap_or_else(|| {
            panic!(
                "the new gateway's actor did not join\n{}",
                learner.transcript()
            )
        });
    learner.signal(libc::SIGINT);
    let status = learner
        .wait_exit(Duration::from_secs(60))
        .expect("learner ends");
    assert!(status.success(), "{}", learner.transcript());
    assert!(again.proc.wait_exit(Duration::from_secs(30)).is_some());
    // The rejoined actor took its id's next generation, as a hand-started actor does.
    let s = run.summary();
    let mut generations: Vec<u64> = s["ipc"]["actors"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["id"] == 1)
        .map(|a| a["generation"].as_u64().unwrap())
        .collect();
    generations.sort_unstable();
    assert_eq!(generations, [0, 1], "{s}");
}

/// A wrong key, another config and garbage on the port are each refused with one line, and
/// the run goes on.
#[test]
fn wrong_keys_other_configs_and_garbage_are_refused() {
    let run = Run::new("ref");
    let port = free_port();
    let mut learner = free_running_listener(&run, port);
    // Garbage straight onto the TCP port: Zenoh's handshake refuses it, one line.
    {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        let _ = s.write_all(&[0xA5; 4096]);
    }
    let refused = |p: &Proc| {
        p.stderr()
            .iter()
            .filter(|l| l.starts_with("uavnes: network: refused a connection"))
            .count()
    };
    let start = std::time::Instant::now();
    while refused(&learner) == 0 && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(refused(&learner), 1, "{}", learner.transcript());
    let bad_key = run.dir.join("other.key");
    std::fs::write(&bad_key, format!("{}\n", "ab".repeat(32))).unwrap();
    let mut g = gateway(&run, port, &bad_key.display().to_string(), "h1", "", &[]);
    let status = g
        .proc
        .wait_exit(Duration::from_secs(30))
        .expect("gateway exits");
    assert!(!status.success());
    let err = g.proc.stderr();
    assert_eq!(err.len(), 1, "{err:?}");
    assert!(
        err[0].contains("refused this gateway: wrong run key"),
        "{err:?}"
    );
    learner
        .wait_line(Duration::from_secs(10), |l| {
            l.contains("refused gateway \"h1\"") && l.contains("wrong run key")
        })
        .unwrap_or_else(|| panic!("{}", learner.transcript()));
    let mut g = gateway(
        &run,
        port,
        &key_of(&run),
        "h2",
        "",
        &["--set", "users.count=41"],
    );
    let status = g
        .proc
        .wait_exit(Duration::from_secs(30))
        .expect("gateway exits");
    assert!(!status.success());
    let err = g.proc.stderr();
    assert!(
        err.len() == 1 && err[0].contains("config fingerprint"),
        "{err:?}"
    );
    // Messages that are not frames, and a frame with a token nobody was given, over Zenoh
    // itself: dropped and counted, one line each.
    {
        use zenoh::Wait;
        let ep = uavnes_net::Endpoint::parse(&port.to_string()).unwrap();
        let z =
            uavnes_net::link::connect(&ep, None, Duration::from_secs(5), Duration::from_secs(5))
                .unwrap();
        let up = uavnes_net::link::up_key(&uavnes_wire::RunId::new(&run.id).unwrap());
        z.put(&up, vec![0x5Au8; 100]).wait().unwrap();
        let mut forged = Vec::new();
        uavnes_net::frame::Frame::Bye { token: 42 }.encode(&mut forged);
        z.put(&up, forged).wait().unwrap();
        z.close().wait().unwrap();
    }
    learner
        .wait_line(Duration::from_secs(10), |l| {
            l.contains("dropped a network message: not a uavnes frame")
        })
        .unwrap_or_else(|| panic!("{}", learner.transcript()));
    learner
        .wait_line(Duration::from_secs(10), |l| {
            l.contains("dropped a network message: a token no gateway")
        })
        .unwrap_or_else(|| panic!("{}", learner.transcript()));
    let mut g = gateway(&run, port, &key_of(&run), "h3", "", &[]);
    g.proc
        .wait_line(Duration::from_secs(30), |l| l.starts_with("gateway h3"))
        .unwrap();
    learner
        .wait_line(Duration::from_secs(30), |l| {
            l.contains("gateway \"h3\"") && l.contains("connected")
        })
        .unwrap_or_else(|| panic!("{}", learner.transcript()));
    learner.signal(libc::SIGINT);
    assert!(
        learner
            .wait_exit(Duration::from_secs(60))
            .unwrap()
            .success(),
        "{}",
        learner.transcript()
    );
    assert!(
        g.proc.wait_exit(Duration::from_secs(30)).unwrap().success(),
        "{}",
        g.proc.transcript()
    );
}

/// Free-running with a small buffer and `on_full = "block"`: the learner takes rows slower than
/// the actors make them, so the credits between hub and gateway are what hold the remote actor
/// back; every row is still accounted for and none dropped. An actor id a local actor holds is
/// refused to the gateway's actor, with one line on each side.
#[test]
fn backpressure_crosses_the_network_and_taken_ids_are_refused() {
    let run = Run::new("bp");
    let port = free_port();
    // 2 rows per update (batch 128, 64 samples per insert): the actors are far faster.
    let extra = [
        "--set",
        "train.lockstep=false",
        "--set",
        "ipc.subscriber_buffer=2",
        "--set",
        "ipc.batch_rows=16",
        "--set",
        "rate_limiter.on_full=\"block\"",
        "--set",
        "rate_limiter.samples_per_insert=64",
        "--set",
        "maddpg.batch_size=128",
    ];
    let mut learner = listening(&run, 1, LONG, port, &extra);
    let mut gw = gateway(&run, port, &key_of(&run), "h1", "0,1", &[]);
    learner
        .wait_line(Duration::from_secs(60), |l| {
            l.starts_with("actor 1 ") && l.contains("joined")
        })
        .unwrap_or_else(|| panic!("remote actor 1 did not join\n{}", learner.transcript()));
    std::thread::sleep(Duration::from_secs(2));
    learner.signal(libc::SIGINT);
    let status = learner
        .wait_exit(Duration::from_secs(240))
        .expect("learner ends");
    assert!(status.success(), "{}", learner.transcript());
    assert!(
        gw.proc
            .wait_exit(Duration::from_secs(30))
            .unwrap()
            .success(),
        "{}",
        gw.proc.transcript()
    );
    let out = learner.stdout().join("\n");
    assert!(out.contains("every row accounted for"), "{out}");
    assert!(
        out.contains("refused actor 0 (pid ")
            && out.contains("of gateway \"h1\": actor id already taken"),
        "{out}"
    );
    let err = gw.proc.stderr().join("\n");
    assert!(err.contains("the learner refused actor 0"), "{err}");
    // The remote actor met the learner's pace: its sends waited (its own count, in its log).
    let log = std::fs::read_to_string(run.dir.join("gateway-h1/actor-1.log")).unwrap();
    let waited: u64 = log
        .lines()
        .find_map(|l| {
            l.split(", ")
                .find_map(|p| p.strip_suffix(" sends waited for the learner"))
        })
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{log}"));
    assert!(waited > 0, "{log}");
    let s = run.summary();
    assert_eq!(s["learner"]["rows_dropped"], 0, "{s}");
    let remote = s["ipc"]["actors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["id"] == 1)
        .cloned()
        .unwrap_or_else(|| panic!("no session of actor 1: {s}"));
    assert_eq!(remote["rows_accounted"], true, "{remote}");
    assert!(remote["rows_received"].as_u64().unwrap() > 0, "{remote}");
}

/// A SIGKILLed learner: the gateway notices, stops its actors and exits, and its host's files
/// are gone.
#[test]
fn a_killed_learner_ends_the_gateway_and_its_actors() {
    let run = Run::new("lk");
    let port = free_port();
    let learner = free_running_listener(&run, port);
    let mut gw = gateway(&run, port, &key_of(&run), "h1", "1,2", &[]);
    learner
        .wait_lines(2, Duration::from_secs(60), |l| {
            (l.starts_with("actor 1 ") || l.starts_with("actor 2 ")) && l.contains("joined")
        })
        .unwrap_or_else(|| panic!("remote actors did not join\n{}", learner.transcript()));
    learner.signal(libc::SIGKILL);
    let status = gw
        .proc
        .wait_exit(Duration::from_secs(20))
        .expect("the gateway exits by itself");
    assert!(!status.success());
    let err = gw.proc.stderr().join("\n");
    assert!(err.contains("the learner is gone"), "{err}");
    std::thread::sleep(Duration::from_millis(500));
    let left = domain_files(&run, &gw.domain);
    assert!(left.is_empty(), "{left:?}");
    // The learner's own files: `uavnes clean` of the dead run.
    let mut c = Proc::spawn(&["clean", "--run", &run.id]);
    assert!(
        c.wait_exit(Duration::from_secs(30)).unwrap().success(),
        "{}",
        c.transcript()
    );
}
