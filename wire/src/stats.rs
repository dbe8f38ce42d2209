//! `uavnes/<run>/stats`: the learner's live counters for `uavnes inspect`.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{Node, ipc};

use super::error::WireError;
use super::qos::{HostsService, StatsService, hosts_name, open_hosts, open_stats, stats_name};
use super::time::monotonic_ns;
use super::types::{FORMAT_VERSION, HostStats, LearnerStats};
use super::{Recv, RunId, WireParams};

/// Learner side. Per-thread.
pub struct StatsPublisher {
    name: String,
    fingerprint: u64,
    _service: StatsService,
    publisher: Publisher<ipc::Service, LearnerStats, ()>,
}

impl StatsPublisher {
    pub fn create(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
    ) -> Result<StatsPublisher, WireError> {
        let name = stats_name(run);
        let service = open_stats(node, run, params)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|source| WireError::CreatePublisher {
                service: name.clone(),
                source,
            })?;
        Ok(StatsPublisher {
            name,
            fingerprint: params.fingerprint,
            _service: service,
            publisher,
        })
    }

    /// Delivers the newest statistics (history) to subscribers that joined since the last
    /// publication.
    pub fn update_connections(&self) -> Result<(), WireError> {
        self.publisher
            .update_connections()
            .map_err(|source| WireError::Connect {
                service: self.name.clone(),
                source,
            })
    }

    /// Publishes `stats` (format version, fingerprint and time are filled in).
    pub fn publish(&self, stats: &LearnerStats) -> Result<usize, WireError> {
        let mut s = *stats;
        s.format_version = FORMAT_VERSION;
        s.fingerprint = self.fingerprint;
        s.time_ns = monotonic_ns();
        self.publisher
            .send_copy(s)
            .map_err(|source| WireError::Send {
                service: self.name.clone(),
                source,
            })
    }
}

/// `inspect` side. Per-thread.
pub struct StatsSubscriber {
    name: String,
    fingerprint: Option<u64>,
    _service: StatsService,
    subscriber: Subscriber<ipc::Service, LearnerStats, ()>,
}

impl StatsSubscriber {
    /// `expected_fingerprint`: `None` accepts any config (inspect may not know it).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
        expected_fingerprint: Option<u64>,
    ) -> Result<StatsSubscriber, WireError> {
        let name = stats_name(run);
        let service = open_stats(node, run, params)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|source| WireError::CreateSubscriber {
                service: name.clone(),
                source,
            })?;
        Ok(StatsSubscriber {
            name,
            fingerprint: expected_fingerprint,
            _service: service,
            subscriber,
        })
    }

    /// The newest statistics, if any arrived since the last call.
    pub fn latest(&self) -> Result<Recv<LearnerStats>, WireError> {
        let mut newest = None;
        loop {
            match self.subscriber.receive() {
                Ok(Some(s)) => newest = Some(*s.payload()),
                Ok(None) => break,
                Err(source) => {
                    return Err(WireError::Receive {
                        service: self.name.clone(),
                        source,
                    });
                }
            }
        }
        let Some(s) = newest else {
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
    name: String,
    _service: HostsService,
    publisher: Publisher<ipc::Service, HostStats, ()>,
}

impl HostsPublisher {
    pub fn create(node: &Node<ipc::Service>, run: &RunId) -> Result<HostsPublisher, WireError> {
        let name = hosts_name(run);
        let service = open_hosts(node, run)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|source| WireError::CreatePublisher {
                service: name.clone(),
                source,
            })?;
        Ok(HostsPublisher {
            name,
            _service: service,
            publisher,
        })
    }

    /// Publishes `hosts` (format version and time filled in).
    pub fn publish(&self, hosts: &HostStats) -> Result<usize, WireError> {
        let mut h = *hosts;
        h.format_version = FORMAT_VERSION;
        h.time_ns = monotonic_ns();
        self.publisher
            .send_copy(h)
            .map_err(|source| WireError::Send {
                service: self.name.clone(),
                source,
            })
    }
}

/// `inspect`'s side of `uavnes/<run>/hosts`. Per-thread.
pub struct HostsSubscriber {
    name: String,
    _service: HostsService,
    subscriber: Subscriber<ipc::Service, HostStats, ()>,
}

impl HostsSubscriber {
    pub fn open(node: &Node<ipc::Service>, run: &RunId) -> Result<HostsSubscriber, WireError> {
        let name = hosts_name(run);
        let service = open_hosts(node, run)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|source| WireError::CreateSubscriber {
                service: name.clone(),
                source,
            })?;
        Ok(HostsSubscriber {
            name,
            _service: service,
            subscriber,
        })
    }

    /// The newest snapshot, if one arrived since the last call.
    pub fn latest(&self) -> Result<Option<HostStats>, WireError> {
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
