//! The paper's simulation experiments as one reproducible matrix. A spec ([`spec::Spec`]) names tasks,
//! observation presets, policy interfaces, seeds and a scale; [`plan::Plan`] expands it into jobs
//! (collect → cache → train → eval) that are `fingereye` command lines with dependencies;
//! [`store::Store`] keeps their state in the experiment folder so that jobs are idempotent and
//! resumable; [`cluster`] writes Slurm array jobs and Kubernetes Indexed Jobs over the same plan; and
//! [`report`] turns the evaluations into the paper's tables.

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
