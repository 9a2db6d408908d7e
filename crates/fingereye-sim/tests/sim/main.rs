//! Integration tests of the twin: plate, cameras, tactile maps, grasp, rollouts and the three tasks.
//!
//! One test binary for the crate's integration tests (each file a module), so the dependencies are
//! linked once instead of once per file.

mod cameras;
mod grasp;
mod joints;
mod plate;
mod rollout;
mod tactile;
mod task_coin;
mod task_nut;
mod task_peg;
