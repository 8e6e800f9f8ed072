//! Criterion benches of the exemplar memory.
fn main() {}
