//! `fingereye bench policy`: our training step (batch 256, paper size) and batch-1 inference against the
//! PyTorch twin `bench/policy_torch.py`, same architecture and shapes, same thread count, same run.
//!
//! The twin runs in a virtual environment with `torch` from PyPI that the bench creates on first use
//! (`~/.cache/fingereye/policy-bench-venv`), or under `--python`.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{bail, Context, Result};
use fingereye_policy::bench::{profile_phases, time_policy};
use fingereye_policy::burn::tensor::Device;
use fingereye_policy::config::PolicyConfig;

/// Arguments of `fingereye bench policy`.
#[derive(Debug, clap::Args)]
pub struct BenchPolicyArgs {
    /// Training batch size.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Timed training steps (after one warm-up).
    #[arg(long, default_value_t = 3)]
    pub train_steps: usize,
    /// Timed batch-1 inferences.
    #[arg(long, default_value_t = 50)]
    pub infer_runs: usize,
    /// Threads for both (RAYON_NUM_THREADS for ours, torch.set_num_threads for PyTorch).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Python with torch installed (default: the bench's own venv, created on first use).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip PyTorch (our numbers only, no ratios).
    #[arg(long)]
    pub no_torch: bool,
    /// Also profile our step and inference per phase (tokenizers, encoder, decoder, head + loss, backward,
    /// AdamW, EMA), each phase synchronised by a read-back.
    #[arg(long)]
    pub profile: bool,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    pub json: bool,
}

/// The bench venv's python, creating the venv and installing torch on first use.
fn torch_python() -> Result<PathBuf> {
    let home = std::env::var_os("HOME").context("HOME is not set")?;
    let venv = Path::new(&home).join(".cache/fingereye/policy-bench-venv");
    let py = venv.join("bin/python3");
    let has_torch = |p: &Path| {
        Command::new(p)
            .args(["-c", "import torch"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if py.exists() && has_torch(&py) {
        return Ok(py);
    }
    eprintln!(
        "creating {} with torch from PyPI (first use; large download)",
        venv.display()
    );
    let ok = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .status()
        .context("running python3 -m venv")?;
    if !ok.success() {
        bail!("python3 -m venv {} failed", venv.display());
    }
    let ok = Command::new(&py)
        .args(["-m", "pip", "install", "--quiet", "torch", "numpy"])
        .status()
        .context("running pip install torch")?;
    if !ok.success() || !has_torch(&py) {
        bail!("installing torch into {} failed", venv.display());
    }
    Ok(py)
}

/// The PyTorch twin script of the source tree.
fn script() -> Result<PathBuf> {
    let p = crate::source_file("bench/policy_torch.py");
    if p.exists() {
        Ok(p)
    } else {
        anyhow::bail!(
            "{} not found (run from a checkout or set FINGEREYE_SOURCE to one)",
            p.display()
        )
    }
}

/// Runs `fingereye bench policy`.
pub fn run(args: &BenchPolicyArgs) -> Result<ExitCode> {
    // rayon's global pool reads this once, before its first use.
    std::env::set_var("RAYON_NUM_THREADS", args.threads.to_string());
    let config = PolicyConfig::paper();
    outln!(
        "bench policy: {} paper size, {} parameters, batch {}, {} threads",
        config.model.variant_name(),
        config.param_count(),
        args.batch,
        args.threads
    );
    let ours = time_policy(
        &config,
        args.batch,
        args.train_steps,
        args.infer_runs,
        &Device::flex(),
    )?;
    outln!(
        "burn-flex: train step {:.3} s (median of {}), batch-1 inference median {:.2} ms, p90 {:.2} ms",
        ours.train_step_s,
        ours.train_steps_s.len(),
        ours.infer.median_s * 1e3,
        ours.infer.p90_s * 1e3
    );
    if let Some(b) = ours.breakdown.last() {
        outln!(
            "  where a step goes: forward+loss {:.3} s, backward {:.3} s, AdamW {:.3} s, EMA {:.3} s",
            b.forward_s,
            b.backward_s,
            b.optimizer_s,
            b.ema_s
        );
    }
    let profile = if args.profile {
        let p = profile_phases(
            &config,
            args.batch,
            args.train_steps,
            args.infer_runs,
            &Device::flex(),
        )?;
        out!("{}", p.table());
        Some(p)
    } else {
        None
    };
    let mut torch: Option<serde_json::Value> = None;
    if !args.no_torch {
        let py = match &args.python {
            Some(p) => p.clone(),
            None => torch_python()?,
        };
        let out = Command::new(&py)
            .arg(script()?)
            .args(["--batch", &args.batch.to_string()])
            .args(["--train-steps", &args.train_steps.to_string()])
            .args(["--infer-runs", &args.infer_runs.to_string()])
            .args(["--threads", &args.threads.to_string()])
            .args(["--summary-dim", &config.model.summary_dim.to_string()])
            .output()
            .with_context(|| format!("running {}", py.display()))?;
        if !out.status.success() {
            bail!(
                "the PyTorch twin failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text.lines().last().unwrap_or_default();
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("parsing the twin's output {line:?}"))?;
        outln!(
            "{}: train step {:.3} s, batch-1 inference median {:.2} ms ({} parameters)",
            v["framework"].as_str().unwrap_or("torch"),
            v["train_step_s"].as_f64().unwrap_or(f64::NAN),
            v["infer_median_s"].as_f64().unwrap_or(f64::NAN) * 1e3,
            v["params"]
        );
        torch = Some(v);
    }
    let ratio = |ours: f64, key: &str| {
        torch
            .as_ref()
            .and_then(|t| t[key].as_f64())
            .map(|theirs| ours / theirs)
    };
    let train_ratio = ratio(ours.train_step_s, "train_step_s");
    let infer_ratio = ratio(ours.infer.median_s, "infer_median_s");
    if let (Some(t), Some(i)) = (train_ratio, infer_ratio) {
        outln!("ratios (ours / PyTorch): train step {t:.2}×, batch-1 inference {i:.2}×");
    }
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "train_step_ratio": train_ratio,
                "infer_ratio": infer_ratio,
                "ours": ours,
                "profile": profile,
                "torch": torch,
                "threads": args.threads,
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}
