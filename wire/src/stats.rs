//! The live snapshots `uavnes inspect` reads: `uavnes/<run>/stats` (the learner's counters) and
//! `uavnes/<run>/hosts` (the network hub's remote hosts). Both are one plain-data value,
//! history 1, newest only: [`Latest`] publishes, [`Newest`] reads.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{Node, ZeroCopySend, ipc};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::error::WireError;
use super::qos::{hosts_name, open_hosts, open_stats, stats_name};
use super::time::monotonic_ns;
use super::types::{FORMAT_VERSION, HostStats, LearnerStats};
use super::{Recv, RunId, WireParams};

type Snapshot<T> = PortFactory<ipc::Service, T, ()>;

/// The publishing side of a snapshot service. Per-thread.
struct Latest<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> {
    name: String,
    _service: Snapshot<T>,
    publisher: Publisher<ipc::Service, T, ()>,
}

impl<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> Latest<T> {
    fn create(name: String, service: Snapshot<T>) -> Result<Latest<T>, WireError> {
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|source| WireError::CreatePublisher {
                service: name.clone(),
                source,
            })?;
        Ok(Latest {
            name,
            _service: service,
            publisher,
        })
    }

    fn send(&self, v: T) -> Result<usize, WireError> {
        self.publisher
            .send_copy(v)
            .map_err(|source| WireError::Send {
                service: self.name.clone(),
                source,
            })
    }
}

/// The reading side: the newest value since the last call. Per-thread.
struct Newest<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> {
    name: String,
    _service: Snapshot<T>,
    subscriber: Subscriber<ipc::Service, T, ()>,
}

impl<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> Newest<T> {
    fn open(name: String, service: Snapshot<T>) -> Result<Newest<T>, WireError> {
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|source| WireError::CreateSubscriber {
                service: name.clone(),
                source,
            })?;
        Ok(Newest {
            name,
            _service: service,
            subscriber,
        })
    }

    fn newest(&self) -> Result<Option<T>, WireError> {
        let mut newest = None;
        loop {
            match self.subscriber.receive() {
                Ok(Some(s)) => newest = Some(*s.payload()),
                Ok(None) => return Ok(newest),
                Err(source) => {
                    return Err(WireError::Receive {
                        service: self.name.clone(),
                        source,
                    });
                }
            }
        }
    }
}

/// Learner side of `uavnes/<run>/stats`. Per-thread.
pub struct StatsPublisher {
    fingerprint: u64,
    inner: Latest<LearnerStats>,
}

impl StatsPublisher {
    pub fn create(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
    ) -> Result<StatsPublisher, WireError> {
        Ok(StatsPublisher {
            fingerprint: params.fingerprint,
            inner: Latest::create(stats_name(run), open_stats(node, run, params)?)?,
        })
    }

    /// Delivers the newest statistics (history) to subscribers that joined since the last
    /// publication.
    pub fn update_connections(&self) -> Result<(), WireError> {
        self.inner
            .publisher
            .update_connections()
            .map_err(|source| WireError::Connect {
                service: self.inner.name.clone(),
                source,
            })
    }

    /// Publishes `stats` (format version, fingerprint and time are filled in).
    pub fn publish(&self, stats: &LearnerStats) -> Result<usize, WireError> {
        let mut s = *stats;
        s.format_version = FORMAT_VERSION;
        s.fingerprint = self.fingerprint;
        s.time_ns = monotonic_ns();
        self.inner.send(s)
    }
}

/// `inspect` side of `uavnes/<run>/stats`. Per-thread.
pub struct StatsSubscriber {
    fingerprint: Option<u64>,
    inner: Newest<LearnerStats>,
}

impl StatsSubscriber {
    /// `expected_fingerprint`: `None` accepts any config (inspect may not know it).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
        expected_fingerprint: Option<u64>,
    ) -> Result<StatsSubscriber, WireError> {
        Ok(StatsSubscriber {
            fingerprint: expected_fingerprint,
            inner: Newest::open(stats_name(run), open_stats(node, run, params)?)?,
        })
    }

    /// The newest statistics, if any arrived since the last call.
    pub fn latest(&self) -> Result<Recv<LearnerStats>, WireError> {
        let Some(s) = self.inner.newest()? else {
            return Ok(Recv::Empty);
        };
        let check = match self.fingerprint {
            Some(fp) => s.validate(fp),
            None => s.validate(s.fingerprint),
        };
        Ok(match check {
            Ok(()) => Recv::Msg(s),
            Err(e) => Recv::Rejected(e),
        })
    }
}

/// The network hub's side of `uavnes/<run>/hosts`. Per-thread.
pub struct HostsPublisher {
    inner: Latest<HostStats>,
}

impl HostsPublisher {
    pub fn create(node: &Node<ipc::Service>, run: &RunId) -> Result<HostsPublisher, WireError> {
        Ok(HostsPublisher {
            inner: Latest::create(hosts_name(run), open_hosts(node, run)?)?,
        })
    }

    /// Publishes `hosts` (format version and time filled in).
    pub fn publish(&self, hosts: &HostStats) -> Result<usize, WireError> {
        let mut h = *hosts;
        h.format_version = FORMAT_VERSION;
        h.time_ns = monotonic_ns();
        self.inner.send(h)
    }
}

/// `inspect`'s side of `uavnes/<run>/hosts`. Per-thread.
pub struct HostsSubscriber {
    inner: Newest<HostStats>,
}

impl HostsSubscriber {
    pub fn open(node: &Node<ipc::Service>, run: &RunId) -> Result<HostsSubscriber, WireError> {
        Ok(HostsSubscriber {
            inner: Newest::open(hosts_name(run), open_hosts(node, run)?)?,
        })
    }

    /// The newest snapshot, if one arrived since the last call.
    pub fn latest(&self) -> Result<Option<HostStats>, WireError> {
        self.inner.newest()
    }
}
