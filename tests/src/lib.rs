//! Whole-session tests of the stack (see `tests/`): a robot node on
//! simulated arms, the collector and real Zenoh in one process, recorded
//! and replayed on virtual CAN buses. This library holds nothing; the tests
//! are in `tests/tests/`.
