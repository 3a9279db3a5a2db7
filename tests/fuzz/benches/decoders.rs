//! Every decoder, 10⁶ mutated inputs each by default (`cargo bench -p
//! decoder_fuzz --bench decoders [-- INPUTS [NAME-PREFIX]]`): a table of inputs tried,
//! accepted, refused, panics, the largest allocation and the rate, as
//! `docs/security.md` shows it. Exit 1 if any decoder panicked.

use decoder_fuzz::{CountingAlloc, fuzz, targets};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() {
    let inputs: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let scratch = decoder_fuzz::scratch_dir().expect("a scratch folder");
    let only = std::env::args()
        .skip(1)
        .rfind(|a| a.parse::<u64>().is_err() && !a.starts_with('-'));
    let targets = match targets(scratch.path()) {
        Ok(t) => t
            .into_iter()
            .filter(|t| only.as_ref().is_none_or(|o| t.name.starts_with(o.as_str())))
            .collect::<Vec<_>>(),
        Err(e) => {
            eprintln!("decoders: cannot build the targets: {e}");
            std::process::exit(2);
        }
    };
    println!("| decoder | inputs | accepted | refused | panics | largest allocation | largest seed | inputs/s |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut panics = 0;
    for (i, t) in targets.iter().enumerate() {
        let r = fuzz(t, inputs, 0xbe9c_0000 + i as u64);
        panics += r.panics;
        println!(
            "| `{}` | {} | {} | {} | {} | {:.1} KiB | {:.1} KiB | {:.0} |",
            r.name,
            r.inputs,
            r.accepted,
            r.refused,
            r.panics,
            r.largest_allocation_bytes as f64 / 1024.0,
            r.largest_seed_bytes as f64 / 1024.0,
            r.rate_per_s()
        );
        for c in &r.crashes {
            println!("    panic: {} (input of {} bytes)", c.message, c.input.len());
        }
    }
    if panics > 0 {
        std::process::exit(1);
    }
}
