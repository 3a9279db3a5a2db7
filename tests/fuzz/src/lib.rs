//! # decoder_fuzz
//!
//! Seeded mutation fuzzing, on the stable toolchain, of every decoder that
//! takes bytes from outside the process: CDR messages (every type of the
//! wire contract), Damiao CAN frames, MCAP episodes (open and read,
//! validate, recover), TOML configurations and policy checkpoints.
//!
//! Each [`Target`] has real samples as seeds ([`targets()`]); the
//! [`Mutator`] derives inputs from them (bit flips, random and boundary
//! bytes, 32-bit length fields set to 0, 2³¹ or 2³²−1, insertions,
//! deletions, truncations, splices of two seeds), deterministically from a
//! seed. [`fuzz`] feeds a target `n` inputs and reports what it did with
//! them: accepted, refused with a named error, or panicked (caught, with
//! the input kept), and the largest single allocation any input caused
//! (with [`CountingAlloc`] as the binary's global allocator): a length
//! field of 2³² must be refused before anything is allocated for it.
//!
//! The tests run a small budget of every target; `cargo bench -p
//! decoder_fuzz` runs ≥ 10⁶ inputs per target and prints the table of
//! `docs/security.md`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

pub mod targets;

pub use targets::targets;

/// A global allocator that remembers the largest single request and
/// refuses any above [`CountingAlloc::LIMIT_BYTES`] (an allocation that
/// large from one input is a bug the harness reports, not a reason to
/// exhaust the machine).
#[derive(Debug)]
pub struct CountingAlloc;

static LARGEST_BYTES: AtomicUsize = AtomicUsize::new(0);

impl CountingAlloc {
    /// Requests above this fail (1 GiB).
    pub const LIMIT_BYTES: usize = 1 << 30;

    /// The largest request since the last reset, and reset.
    pub fn take_largest() -> usize {
        LARGEST_BYTES.swap(0, Ordering::Relaxed)
    }

    fn note(size: usize) -> bool {
        LARGEST_BYTES.fetch_max(size, Ordering::Relaxed);
        size <= Self::LIMIT_BYTES
    }
}

// SAFETY: every call is forwarded to `System` unchanged, or refused with a
// null pointer (which `GlobalAlloc` allows).
#[expect(unsafe_code, reason = "a global allocator is an unsafe trait; it forwards to System")]
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !Self::note(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's layout, as `GlobalAlloc::alloc` requires.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !Self::note(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if !Self::note(new_size) {
            return std::ptr::null_mut();
        }
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// A scratch folder for the sample episode and the file targets' inputs: on
/// a tmpfs where there is one (`recover` writes and syncs a file per input).
pub fn scratch_dir() -> std::io::Result<tempfile::TempDir> {
    if std::path::Path::new("/dev/shm").is_dir() {
        tempfile::tempdir_in("/dev/shm")
    } else {
        tempfile::tempdir()
    }
}

/// The targets that get a tenth of the budget: each input builds the whole
/// network (checkpoints) or writes, syncs and validates a file (recover).
pub fn is_slow(name: &str) -> bool {
    name.starts_with("checkpoint/") || name == "mcap/recover"
}

/// A decoder run on one input: `Ok` if accepted, else the error as the
/// user sees it.
pub type Decode = Box<dyn Fn(&[u8]) -> Result<(), String>>;

/// One decoder under test.
pub struct Target {
    /// `family/name`, e.g. `cdr/ArmState`.
    pub name: String,
    /// Real samples the inputs are derived from.
    pub seeds: Vec<Vec<u8>>,
    /// Mutations land in the first `hot_prefix_bytes` of a seed four times
    /// in five (where the decoder parses, e.g. a safetensors header ahead
    /// of megabytes of weights); 0: anywhere.
    pub hot_prefix_bytes: usize,
    /// Decode one input: `Ok` if accepted, else the error as the user sees
    /// it.
    pub run: Decode,
}

impl std::fmt::Debug for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Target")
            .field("name", &self.name)
            .field("seeds", &self.seeds.len())
            .finish()
    }
}

/// Values a length or count field is set to.
const BOUNDARY_U32: [u32; 8] = [0, 1, 0x7f, 0xff, 0x7fff_ffff, 0x8000_0000, 0xffff_fffe, 0xffff_ffff];
/// Bytes that mean something to text formats.
const TEXT_TOKENS: [&[u8]; 12] = [
    b"\"",
    b"[",
    b"]",
    b"{",
    b"}",
    b"=",
    b"\n",
    b"-1",
    b"1e309",
    b"99999999999999999999",
    b"nan",
    b"[[a]]",
];

/// Derives inputs from seeds, deterministically.
#[derive(Debug)]
pub struct Mutator {
    rng: SmallRng,
}

impl Mutator {
    /// A mutator whose inputs follow from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    fn position(&mut self, len: usize, hot: usize) -> usize {
        if len == 0 {
            return 0;
        }
        let span = if hot > 0 && hot < len && self.rng.random_range(0..5) != 0 {
            hot
        } else {
            len
        };
        self.rng.random_range(0..span)
    }

    /// Write into `out` a mutation of one of `seeds` (1 to 4 stacked
    /// edits; one input in twenty is a seed unchanged).
    pub fn mutate(&mut self, seeds: &[Vec<u8>], hot: usize, out: &mut Vec<u8>) {
        out.clear();
        if seeds.is_empty() {
            return;
        }
        let base = &seeds[self.rng.random_range(0..seeds.len())];
        out.extend_from_slice(base);
        if self.rng.random_range(0..20) == 0 {
            return;
        }
        for _ in 0..self.rng.random_range(1..=4) {
            let len = out.len();
            match self.rng.random_range(0..10) {
                0 | 1 => {
                    if len > 0 {
                        let i = self.position(len, hot);
                        out[i] ^= 1 << self.rng.random_range(0..8);
                    }
                }
                2 => {
                    if len > 0 {
                        let i = self.position(len, hot);
                        out[i] = self.rng.random();
                    }
                }
                3 | 4 => {
                    // A length or count field.
                    if len >= 4 {
                        let i = self.position(len - 3, hot);
                        let v = BOUNDARY_U32[self.rng.random_range(0..BOUNDARY_U32.len())];
                        let bytes = if self.rng.random() {
                            v.to_le_bytes()
                        } else {
                            v.to_be_bytes()
                        };
                        out[i..i + 4].copy_from_slice(&bytes);
                    }
                }
                5 => {
                    let i = self.position(len + 1, hot).min(len);
                    let n = self.rng.random_range(1..=16);
                    let bytes: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
                    out.splice(i..i, bytes);
                }
                6 => {
                    if len > 0 {
                        let i = self.position(len, hot);
                        let n = self.rng.random_range(1..=(len - i).min(64));
                        out.drain(i..i + n);
                    }
                }
                7 => {
                    let cut = self.rng.random_range(0..=len);
                    out.truncate(cut);
                }
                8 => {
                    let i = self.position(len + 1, hot).min(len);
                    let token = TEXT_TOKENS[self.rng.random_range(0..TEXT_TOKENS.len())];
                    out.splice(i..i, token.iter().copied());
                }
                _ => {
                    // A piece of another seed.
                    let other = &seeds[self.rng.random_range(0..seeds.len())];
                    if !other.is_empty() && len > 0 {
                        let from = self.rng.random_range(0..other.len());
                        let n = self.rng.random_range(1..=(other.len() - from).min(256));
                        let at = self.position(len, hot);
                        let end = (at + n).min(len);
                        out.splice(at..end, other[from..from + n].iter().copied());
                    }
                }
            }
        }
    }
}

/// A panic a target raised, with the input that raised it.
#[derive(Clone, Debug)]
pub struct Crash {
    /// The panic message.
    pub message: String,
    /// The input.
    pub input: Vec<u8>,
}

/// What a target did with its inputs.
#[derive(Clone, Debug)]
pub struct Report {
    /// The target.
    pub name: String,
    /// Inputs tried.
    pub inputs: u64,
    /// Inputs decoded without an error.
    pub accepted: u64,
    /// Inputs refused with a named error.
    pub refused: u64,
    /// Errors whose text was empty (a refusal that names nothing).
    pub unnamed_errors: u64,
    /// Panics, the first few kept.
    pub panics: u64,
    /// The first panics.
    pub crashes: Vec<Crash>,
    /// The largest single allocation while decoding (0 unless the binary's
    /// global allocator is [`CountingAlloc`]).
    pub largest_allocation_bytes: usize,
    /// The largest seed.
    pub largest_seed_bytes: usize,
    /// Time spent.
    pub elapsed: Duration,
}

impl Report {
    /// Inputs per second.
    pub fn rate_per_s(&self) -> f64 {
        self.inputs as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// Feed `target` `inputs` mutations of its seeds (from `seed`), plus every
/// seed unchanged first. With `FUZZ_DUMP=FILE` in the environment each
/// input is written there before it is decoded (slow): the input of a
/// crash that kills the process (an allocation failure aborts).
pub fn fuzz(target: &Target, inputs: u64, seed: u64) -> Report {
    let mut mutator = Mutator::new(seed);
    let mut report = Report {
        name: target.name.clone(),
        inputs: 0,
        accepted: 0,
        refused: 0,
        unnamed_errors: 0,
        panics: 0,
        crashes: Vec::new(),
        largest_allocation_bytes: 0,
        largest_seed_bytes: target.seeds.iter().map(Vec::len).max().unwrap_or(0),
        elapsed: Duration::ZERO,
    };
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    CountingAlloc::take_largest();
    let started = Instant::now();
    let mut input = Vec::new();
    let seeds = target.seeds.len() as u64;
    let dump = std::env::var_os("FUZZ_DUMP").map(std::path::PathBuf::from);
    for i in 0..inputs.max(seeds) {
        if i < seeds {
            input.clear();
            input.extend_from_slice(&target.seeds[i as usize]);
        } else {
            mutator.mutate(&target.seeds, target.hot_prefix_bytes, &mut input);
        }
        report.inputs += 1;
        if let Some(path) = &dump {
            // An abort (a failed allocation) cannot be caught: the input
            // that caused it is on disk.
            std::fs::write(path, &input).ok();
        }
        match catch_unwind(AssertUnwindSafe(|| (target.run)(&input))) {
            Ok(Ok(())) => report.accepted += 1,
            Ok(Err(e)) => {
                report.refused += 1;
                if e.trim().is_empty() {
                    report.unnamed_errors += 1;
                }
            }
            Err(payload) => {
                report.panics += 1;
                if report.crashes.len() < 5 {
                    let message = payload
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                        .unwrap_or_default();
                    report.crashes.push(Crash {
                        message,
                        input: input.clone(),
                    });
                }
            }
        }
    }
    report.elapsed = started.elapsed();
    report.largest_allocation_bytes = CountingAlloc::take_largest();
    std::panic::set_hook(previous_hook);
    report
}
