//! Letting peers that already exist learn about a new participant before it
//! announces any endpoint.
//!
//! Why: a Fast DDS participant that was running before one of our nodes
//! starts can miss whole sets of that node's endpoints for good. The wire
//! shows it (tests/ros2/README.md, "Fast DDS misses endpoints"): RustDDS
//! pushes our first SEDP DATA(w) samples to the Fast DDS SEDP reader before
//! Fast DDS has processed our SPDP, so Fast DDS drops them (no writer proxy
//! yet) and asks for them again (ACKNACK); the endpoints we create meanwhile
//! are pushed live and arrive before the repair. Fast DDS 3.2
//! (`ReaderHistory::add_change` -> `sorted_vector_insert` with
//! `history_order_cmp`) then appends the repaired sample after the newer
//! one of the same writer whenever the newest change in that reader's history
//! came from another participant, and `StatefulReader::NotifyChanges`
//! (`History::get_change_nts` stops at the first change of that writer with
//! a higher sequence number) never hands it to the EDP listener: the endpoint
//! is acknowledged but never matched.
//!
//! The remedy here keeps every SEDP sample of ours in order: after the
//! DomainParticipant is built (it sends its SPDP at once) and **before** any
//! endpoint exists (ros2-client's Context already creates the
//! `ros_discovery_info` writer), [`wait_for_known_peers`] waits until each
//! non-RustDDS participant it hears of has sent us its own SEDP, which Fast
//! DDS only does after it has processed our SPDP and created its proxies for
//! our SEDP writers. Every sample we publish from then on is accepted on its
//! first push, in order, and no repair is needed. RustDDS peers are not
//! waited for (their SEDP reader keeps samples by sequence number, and they
//! may be waiting too).

use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::{DomainParticipant, DomainParticipantStatusEvent, StatusEvented};

/// Bounds of [`wait_for_known_peers`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SettleLimits {
    /// Always listen this long for SPDP of peers that already exist (Fast DDS
    /// answers a new participant's SPDP at once, and announces itself every
    /// 100 ms while it discovers new participants).
    pub listen: Duration,
    /// Never wait longer than this in total.
    pub max: Duration,
}

impl Default for SettleLimits {
    fn default() -> Self {
        SettleLimits {
            listen: Duration::from_millis(500),
            max: Duration::from_millis(1500),
        }
    }
}

/// What [`wait_for_known_peers`] saw.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Settled {
    /// Non-RustDDS participants heard of.
    pub peers: usize,
    /// Of those, how many sent SEDP before the wait ended.
    pub answered: usize,
    pub waited: Duration,
}

const RUSTDDS_VENDOR: [u8; 2] = [0x01, 0x12];

/// Waits (blocking, polling every 5 ms) until every non-RustDDS participant
/// discovered so far has sent us at least one SEDP sample, at least
/// `limits.listen` and at most `limits.max`. Call it right after building the
/// DomainParticipant, before creating the ros2-client Context: it consumes
/// the participant's status events of that time (there are no endpoints
/// yet whose match events could be lost).
pub fn wait_for_known_peers(dp: &DomainParticipant, limits: SettleLimits) -> Settled {
    let start = Instant::now();
    let status = dp.status_listener();
    let mut peers = Vec::new();
    loop {
        while let Some(ev) = status.try_recv_status() {
            if let DomainParticipantStatusEvent::ParticipantDiscovered { dpd } = ev {
                if dpd.vendor_id.as_bytes() != RUSTDDS_VENDOR && !peers.contains(&dpd.guid.prefix) {
                    peers.push(dpd.guid.prefix);
                }
            }
        }
        let mut answered: Vec<_> = dp
            .discovered_writers()
            .iter()
            .map(|w| w.writer_proxy.remote_writer_guid.prefix)
            .chain(
                dp.discovered_readers()
                    .iter()
                    .map(|r| r.reader_proxy.remote_reader_guid.prefix),
            )
            .filter(|p| peers.contains(p))
            .collect();
        answered.sort();
        answered.dedup();
        let waited = start.elapsed();
        if waited >= limits.max || (waited >= limits.listen && answered.len() == peers.len()) {
            let s = Settled {
                peers: peers.len(),
                answered: answered.len(),
                waited,
            };
            tracing::debug!(?s, "discovery settled");
            return s;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
