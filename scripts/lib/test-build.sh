# Sourced by the check scripts: the binaries they run are those of the test
# build (`cargo test --workspace`). Building them alone (`cargo build -p ...`)
# resolves other features and compiles zenoh, eframe and candle a second
# time (minutes, and gigabytes of disk); after `cargo test --workspace` this
# compiles nothing. Sets $bin to their folder.
cargo test -q --workspace --no-run
bin=target/debug
