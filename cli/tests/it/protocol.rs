//! The learning protocol's command line: `bench learning --seeds`.

use uavnes::bench_learning::parse_seeds;

#[test]
fn seeds_parse_as_ranges_and_lists_and_bad_ones_are_named() {
    assert_eq!(parse_seeds("1-7").unwrap(), vec![1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(parse_seeds("1-3,9").unwrap(), vec![1, 2, 3, 9]);
    assert_eq!(parse_seeds("4").unwrap(), vec![4]);
    for (bad, says) in [
        ("3-1", "empty"),
        ("1,x", "`x`"),
        ("1-3,2", "twice"),
        ("0-5000", "over 1 000"),
        ("", "``"),
    ] {
        let e = parse_seeds(bad).unwrap_err().to_string();
        assert!(e.contains(says), "{bad}: {e}");
    }
}
