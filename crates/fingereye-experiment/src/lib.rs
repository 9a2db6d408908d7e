//! The paper's simulation experiments as one reproducible matrix. A spec ([`spec::Spec`]) names tasks,
//! observation presets, policy interfaces, seeds and a scale; [`plan::Plan`] expands it into jobs
//! (collect → cache → train → eval) that are `fingereye` command lines with dependencies;
//! [`store::Store`] keeps their state in the experiment folder so that jobs are idempotent and
//! resumable; [`cluster`] writes Slurm array jobs and Kubernetes Indexed Jobs over the same plan; and
//! [`report`] turns the evaluations into the paper's tables.
//!
//! # Quick start
//!
//! Plan the shipped smoke matrix (`experiments/smoke.toml`) and check its jobs:
//!
//! ```rust
//! use fingereye_experiment::{Plan, Spec, Stage};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let spec = Spec::from_toml(include_str!("../../../experiments/smoke.toml"))?;
//! // W, W+FE and W+T with the default GEnc+GDec, plus NoEnc+FDec on W+FE: 4 cells of one task.
//! assert_eq!(spec.cells()?.len(), 4);
//! let plan = Plan::new(&spec)?;
//! // One collection and one summary cache for coin; 2 training seeds per cell; 1 evaluation seed per run.
//! assert_eq!(Stage::ALL.map(|stage| plan.stage_jobs(stage).len()), [1, 1, 4 * 2, 4 * 2 * 1]);
//! let collect = &plan.stage_jobs(Stage::Collect)[0];
//! assert_eq!(&collect.argv[..4], ["sim", "collect", "--task", "coin"]);
//! // Every job depends only on earlier jobs, so running them in id order is a valid local schedule.
//! assert!(plan.jobs.iter().all(|job| job.deps.iter().all(|&dep| dep < job.id)));
//! # Ok(())
//! # }
//! ```

pub mod cluster;
pub mod error;
pub mod plan;
pub mod report;
pub mod spec;
pub mod store;

pub use error::{ExperimentError, Result};
pub use plan::{Job, Plan, Stage};
pub use spec::{Cell, Interface, Spec};
pub use store::{JobState, Store};
