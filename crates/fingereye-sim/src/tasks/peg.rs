//! Placeholder: the peg task is being written (see tasks/mod.rs).
