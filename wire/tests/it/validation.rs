//! The learner's admission check of a transition batch (`uavnes_wire::validate_batch`): every
//! malformed header is refused with its cause before a payload value is read, and nothing it
//! accepts lets a reader go past the payload.

use proptest::prelude::*;
use uavnes_wire::{
    BatchExpectation, EpisodeRecord, FORMAT_VERSION, HeaderError, MAX_ACTORS,
    MAX_EPISODES_PER_BATCH, RejectCause, TransitionHeader, validate_batch,
};

const FP: u64 = 0x1234_5678_9abc_def0;
const ROW_LEN: usize = 37;
const ACTOR: u32 = 2;

fn expect() -> BatchExpectation {
    BatchExpectation {
        fingerprint: FP,
        row_len: ROW_LEN,
        actor_id: ACTOR,
    }
}

fn good(rows: u32) -> TransitionHeader {
    TransitionHeader {
        format_version: FORMAT_VERSION,
        actor_id: ACTOR,
        rows,
        row_len: ROW_LEN as u32,
        fingerprint: FP,
        ..Default::default()
    }
}

fn cause(h: &TransitionHeader, payload_len: usize) -> RejectCause {
    validate_batch(h, &expect(), payload_len)
        .expect_err("accepted")
        .cause()
}

#[test]
fn a_consistent_batch_is_accepted_with_its_row_count() {
    assert_eq!(validate_batch(&good(64), &expect(), 64 * ROW_LEN), Ok(64));
    assert_eq!(validate_batch(&good(0), &expect(), 0), Ok(0));
}

#[test]
fn each_malformed_header_is_refused_with_its_cause() {
    let n = 8 * ROW_LEN;
    let mut h = good(8);
    h.format_version = FORMAT_VERSION + 1;
    assert_eq!(cause(&h, n), RejectCause::FormatVersion);
    let mut h = good(8);
    h.fingerprint ^= 1;
    assert_eq!(cause(&h, n), RejectCause::Fingerprint);
    let mut h = good(8);
    h.actor_id = ACTOR + 1;
    assert!(matches!(
        validate_batch(&h, &expect(), n),
        Err(HeaderError::WrongActor { .. })
    ));
    assert_eq!(cause(&h, n), RejectCause::ActorId);
    let mut h = good(8);
    h.actor_id = MAX_ACTORS as u32;
    assert_eq!(cause(&h, n), RejectCause::ActorId);
    let mut h = good(8);
    h.row_len = ROW_LEN as u32 + 1;
    assert_eq!(cause(&h, n), RejectCause::RowLen);
    // More rows announced than the slice holds (the out-of-bounds case), fewer, and a slice
    // that is not a whole number of rows.
    assert_eq!(cause(&good(9), n), RejectCause::PayloadLen);
    assert_eq!(cause(&good(7), n), RejectCause::PayloadLen);
    assert_eq!(cause(&good(8), n + 1), RejectCause::PayloadLen);
    assert_eq!(cause(&good(u32::MAX), n), RejectCause::PayloadLen);
    let mut h = good(8);
    h.episodes_finished = MAX_EPISODES_PER_BATCH as u32 + 1;
    assert_eq!(cause(&h, n), RejectCause::Episodes);
    let mut h = good(8);
    h.episodes_finished = 1;
    h.episodes[0] = EpisodeRecord {
        coverage: f64::NAN,
        ..Default::default()
    };
    assert_eq!(cause(&h, n), RejectCause::Episodes);
    // Every error is one line.
    let e = validate_batch(&good(9), &expect(), n)
        .unwrap_err()
        .to_string();
    assert!(!e.contains('\n') && e.contains("9 rows"), "{e}");
}

fn pick<T: Clone + std::fmt::Debug + 'static>(right: T, any: BoxedStrategy<T>) -> BoxedStrategy<T> {
    prop_oneof![3 => Just(right), 1 => any].boxed()
}

prop_compose! {
    /// Headers that are mostly right, field by field, so every check is reached.
    fn header()(
        format_version in pick(FORMAT_VERSION, any::<u32>().boxed()),
        actor_id in pick(ACTOR, any::<u32>().boxed()),
        rows in prop_oneof![0u32..200, any::<u32>()],
        row_len in pick(ROW_LEN as u32, any::<u32>().boxed()),
        fingerprint in pick(FP, any::<u64>().boxed()),
        seq in any::<u64>(),
        episodes_finished in prop_oneof![0u32..=8, any::<u32>()],
        coverage in pick(0.5f64, any::<f64>().boxed()),
    ) -> TransitionHeader {
        let mut h = TransitionHeader {
            format_version, actor_id, rows, row_len, fingerprint, seq, episodes_finished,
            ..Default::default()
        };
        for e in &mut h.episodes {
            e.coverage = coverage;
        }
        h
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn never_accepts_an_inconsistent_batch(
        h in header(),
        payload_len in prop_oneof![0usize..8000, any::<usize>()],
    ) {
        let consistent = h.format_version == FORMAT_VERSION
            && h.fingerprint == FP
            && h.actor_id == ACTOR
            && h.row_len as usize == ROW_LEN
            && h.rows as usize * ROW_LEN == payload_len
            && h.episodes_finished as usize <= MAX_EPISODES_PER_BATCH
            && (h.episodes_finished == 0 || h.episodes[0].coverage.is_finite());
        match validate_batch(&h, &expect(), payload_len) {
            Ok(rows) => {
                prop_assert!(consistent, "accepted {h:?} with payload {payload_len}");
                prop_assert_eq!(rows, h.rows as usize);
                // The reader's extent lies inside the payload.
                prop_assert!(rows * ROW_LEN <= payload_len);
            }
            Err(e) => {
                prop_assert!(!consistent, "refused a consistent batch: {e}");
                prop_assert!(!e.to_string().contains('\n'));
            }
        }
    }
}
