//! Every decoder that takes bytes from outside, fed mutations of real
//! samples at a small budget (`FUZZ_INPUTS`, default 2 000 per target; the
//! slow ones, `decoder_fuzz::is_slow`, a tenth): no panic, no unnamed error, no allocation
//! beyond 64 MiB, and some inputs refused (a mutator that never broke
//! anything would test nothing). `cargo bench -p decoder_fuzz` runs 10⁶
//! per target.

use decoder_fuzz::{CountingAlloc, fuzz, targets};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn no_decoder_panics_allocates_without_bound_or_refuses_without_a_name() {
    let inputs: u64 = std::env::var("FUZZ_INPUTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2_000);
    // A tmpfs where there is one: the recover target writes (and syncs)
    // a file per input.
    let scratch = decoder_fuzz::scratch_dir().unwrap();
    let targets = targets(scratch.path()).unwrap();
    // 24 top-level message types, 3 Damiao, 4 MCAP, 3 TOML, 2 checkpoint.
    assert!(targets.len() >= 24 + 3 + 4 + 3 + 2, "{} targets", targets.len());
    let mut failures = Vec::new();
    for (i, t) in targets.iter().enumerate() {
        let n = if decoder_fuzz::is_slow(&t.name) {
            inputs / 10
        } else {
            inputs
        };
        let r = fuzz(t, n, 0x5eed_0000 + i as u64);
        eprintln!(
            "{:<28} {:>7} inputs: {:>7} accepted, {:>7} refused, {} panics, largest allocation {} B, {:.1} s",
            r.name,
            r.inputs,
            r.accepted,
            r.refused,
            r.panics,
            r.largest_allocation_bytes,
            r.elapsed.as_secs_f64()
        );
        if r.panics > 0 {
            failures.push(format!(
                "{}: {} panics, first: {:?}",
                r.name, r.panics, r.crashes[0].message
            ));
        }
        if r.unnamed_errors > 0 {
            failures.push(format!("{}: {} errors without a message", r.name, r.unnamed_errors));
        }
        if r.largest_allocation_bytes > 64 << 20 {
            failures.push(format!(
                "{}: an allocation of {} bytes",
                r.name, r.largest_allocation_bytes
            ));
        }
        if r.refused == 0 {
            failures.push(format!("{}: no input refused: the mutations reach nothing", r.name));
        }
        if r.accepted == 0 {
            failures.push(format!("{}: not even the seed accepted", r.name));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The inputs are the same in every run (what a run found, the next finds
/// again): the seeds hold no wall-clock time and no per-process ordering.
#[test]
fn the_sample_episode_is_the_same_bytes_every_time_it_is_written() {
    let a = decoder_fuzz::scratch_dir().unwrap();
    let first = decoder_fuzz::targets::sample_episode(a.path(), 12).unwrap();
    // Long enough for a wall clock's milliseconds to move on.
    std::thread::sleep(std::time::Duration::from_millis(20));
    let b = decoder_fuzz::scratch_dir().unwrap();
    let second = decoder_fuzz::targets::sample_episode(b.path(), 12).unwrap();
    assert_eq!(first.len(), second.len());
    assert!(first == second, "two writes of the sample episode differ");
}
