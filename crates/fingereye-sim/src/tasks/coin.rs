//! Placeholder: the coin task is being written (see tasks/mod.rs).
