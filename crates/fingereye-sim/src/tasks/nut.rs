//! Placeholder: the nut task is being written (see tasks/mod.rs).
