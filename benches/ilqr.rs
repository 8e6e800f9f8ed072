//! Criterion benches of the DARE solver.
fn main() {}
