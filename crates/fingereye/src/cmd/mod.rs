//! One module per subcommand. Each is thin: parse, load and validate the inputs, call the libraries (or
//! the reusable modules of this crate), print.

use std::process::ExitCode;

use anyhow::Result;

use crate::cli::{BenchTarget, CalibrateAction, Cli, Command, DatasetAction, SimAction};

/// `println!` to stdout that returns an error (for `?`) instead of panicking when stdout is closed,
/// e.g. by `fingereye ... | head`.
macro_rules! outln {
    ($($arg:tt)*) => {
        anyhow::Context::context(
            std::io::Write::write_fmt(&mut std::io::stdout(), format_args!("{}\n", format_args!($($arg)*))),
            "writing to stdout",
        )?
    };
}

/// `print!` counterpart of [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {
        anyhow::Context::context(
            std::io::Write::write_fmt(&mut std::io::stdout(), format_args!($($arg)*)),
            "writing to stdout",
        )?
    };
}

pub mod bench;
pub mod cache;
pub mod calibrate;
pub mod collect;
pub mod dataset;
pub mod demo;
pub mod diagnose;
pub mod eval;
pub mod experiment;
pub mod grasp;
pub mod hw;
pub mod interop;
pub mod layout;
pub mod policy_bench;
pub mod render;
pub mod robustness_bench;
pub mod rollout_bench;
pub mod sense;
pub mod sim;
pub mod train;

/// Runs the parsed command line. `Ok` carries the exit code of a run that completed (1 when some
/// inputs failed but the rest was processed); `Err` is a fatal error (the binary exits with 2).
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Layout(args) => layout::run(&args),
        Command::Sense(args) if args.live => {
            let config = args.config.as_deref().ok_or_else(|| {
                anyhow::anyhow!("sense --live needs --config RIG.toml (the rig configuration)")
            })?;
            hw::sense_live(config, args.seconds, args.viz.as_deref())
        }
        Command::Sense(args) => sense::run(&args),
        Command::Record(args) => hw::record(&args),
        Command::Deploy(args) => hw::deploy(&args),
        Command::Teleop(args) => hw::teleop(&args),
        Command::Bench(args) => match args.target {
            BenchTarget::Sense(args) => bench::run(&args),
            BenchTarget::Sim(args) => sim::bench(&args),
            BenchTarget::Policy(args) => policy_bench::run(&args),
            BenchTarget::Render(args) => render::bench(&args),
            BenchTarget::Cache(args) => cache::bench(&args),
            BenchTarget::SenseLive(args) => hw::bench_sense_live(&args),
            BenchTarget::Rollout(args) => rollout_bench::run(&args),
            BenchTarget::Robustness(args) => robustness_bench::run(&args),
        },
        Command::Calibrate(args) => match args.action {
            CalibrateAction::Fit(args) => calibrate::fit(&args),
            CalibrateAction::Simulate(args) => calibrate::simulate(&args),
            CalibrateAction::Sensitivity(args) => calibrate::sensitivity(&args),
        },
        Command::Sim(args) => match args.action {
            SimAction::Run(args) => sim::run(&args),
            SimAction::Grasp(args) => sim::grasp(&args),
            SimAction::Render(args) => render::render(&args),
            SimAction::Collect(args) => collect::run(&args),
            SimAction::Eval(args) => eval::run(&args),
        },
        Command::Dataset(args) => match args.action {
            DatasetAction::Info(args) => dataset::info(&args),
            DatasetAction::Validate(args) => dataset::validate(&args),
            DatasetAction::Export(args) => interop::export(&args),
            DatasetAction::Import(args) => interop::import(&args),
            DatasetAction::Recover(args) => dataset::recover(&args),
        },
        Command::Cache(args) => cache::run(&args),
        Command::Grasp(args) => grasp::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Diagnose(args) => diagnose::run(&args),
        Command::Experiment(args) => experiment::run(&args),
    }
}
