//! `fingereye bench policy`: our training step (batch 256, paper size) and batch-1 inference against the
//! PyTorch twin `bench/policy_torch.py`, same architecture and shapes, same thread count, same run, the two
//! taking turns step by step.
//!
//! The twin runs in a virtual environment with `torch` from PyPI that the bench creates on first use
//! (`~/.cache/fingereye/policy-bench-venv`), or under `--python`.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{bail, Context, Result};
use fingereye_policy::bench::{matmul_kernels, profile_phases, PolicyBench, PolicyTimings};
use fingereye_policy::burn::tensor::Device;
use fingereye_policy::config::PolicyConfig;
use fingereye_policy::runtime::LatencyStats;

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
    /// Hold PyTorch to AVX2 (ATEN_CPU_CAPABILITY, ONEDNN_MAX_CPU_ISA, MKL_ENABLE_INSTRUCTIONS), to pair it
    /// with a build of ours without AVX-512 kernels (`--no-default-features`) as on a CPU without them.
    #[arg(long)]
    pub torch_avx2: bool,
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

/// What holds PyTorch's kernels (ATen's, oneDNN's, MKL's) to AVX2 for `--torch-avx2`.
const TORCH_AVX2: [(&str, &str); 3] = [
    ("ATEN_CPU_CAPABILITY", "avx2"),
    ("ONEDNN_MAX_CPU_ISA", "AVX2"),
    ("MKL_ENABLE_INSTRUCTIONS", "AVX2"),
];

/// The PyTorch twin in `--serve` mode: one training step or one inference per request.
struct TorchTwin {
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    stdout: std::io::BufReader<std::process::ChildStdout>,
    /// Its first line (framework, parameters, threads, batch).
    ready: serde_json::Value,
}

impl TorchTwin {
    fn start(python: &Path, args: &BenchPolicyArgs, config: &PolicyConfig) -> Result<Self> {
        let mut child = Command::new(python)
            .arg(script()?)
            .arg("--serve")
            .args(["--batch", &args.batch.to_string()])
            .args(["--threads", &args.threads.to_string()])
            .args(["--summary-dim", &config.model.summary_dim.to_string()])
            .envs(TORCH_AVX2.iter().copied().filter(|_| args.torch_avx2))
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .with_context(|| format!("starting the PyTorch twin with {}", python.display()))?;
        let stdin = child.stdin.take().context("the twin's stdin")?;
        let stdout = std::io::BufReader::new(child.stdout.take().context("the twin's stdout")?);
        let mut twin = Self {
            child,
            stdin,
            stdout,
            ready: serde_json::Value::Null,
        };
        twin.ready = twin.read_line()?;
        if args.torch_avx2 {
            twin.ready["framework"] = format!(
                "{} (AVX2: {})",
                twin.ready["framework"].as_str().unwrap_or("torch"),
                twin.ready["cpu_capability"].as_str().unwrap_or("?")
            )
            .into();
        }
        if twin.ready["ready"] != serde_json::Value::Bool(true) {
            bail!("the PyTorch twin did not start: {}", twin.ready);
        }
        Ok(twin)
    }

    fn read_line(&mut self) -> Result<serde_json::Value> {
        use std::io::BufRead;
        let mut line = String::new();
        let n = self
            .stdout
            .read_line(&mut line)
            .context("reading the PyTorch twin's answer")?;
        if n == 0 {
            let status = self.child.wait().context("waiting for the PyTorch twin")?;
            bail!("the PyTorch twin stopped ({status}); its error is above");
        }
        serde_json::from_str(line.trim())
            .with_context(|| format!("parsing the twin's answer {line:?}"))
    }

    /// Sends `request` (`train` or `infer`) and returns the seconds it took there.
    fn time(&mut self, request: &str) -> Result<f64> {
        use std::io::Write;
        writeln!(self.stdin, "{request}").context("writing to the PyTorch twin")?;
        self.stdin.flush().context("writing to the PyTorch twin")?;
        let v = self.read_line()?;
        let key = format!("{request}_s");
        v[key.as_str()]
            .as_f64()
            .with_context(|| format!("the twin answered {v} to {request:?}"))
    }
}

impl Drop for TorchTwin {
    fn drop(&mut self) {
        use std::io::Write;
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}

/// Runs `fingereye bench policy`.
pub fn run(args: &BenchPolicyArgs) -> Result<ExitCode> {
    // rayon's global pool reads this once, before its first use.
    std::env::set_var("RAYON_NUM_THREADS", args.threads.to_string());
    let config = PolicyConfig::paper();
    outln!(
        "bench policy: {} paper size, {} parameters, batch {}, {} threads; matmul kernels: {}",
        config.model.variant_name(),
        config.param_count(),
        args.batch,
        args.threads,
        matmul_kernels()
    );
    let mut twin = if args.no_torch {
        None
    } else {
        let py = match &args.python {
            Some(p) => p.clone(),
            None => torch_python()?,
        };
        Some(TorchTwin::start(&py, args, &config)?)
    };
    // Ours and the twin take turns step by step, so that a slow phase of the machine falls on both; the
    // ratios are medians of the paired per-step ratios. Warm-ups: ours 1 step and 5 inferences, the
    // twin's 2 and 10 (its allocator and autograd caches settle later).
    let mut ours = PolicyBench::new(&config, args.batch, &Device::flex())?;
    ours.train_step()?;
    if let Some(t) = twin.as_mut() {
        t.time("train")?;
        t.time("train")?;
    }
    let (mut our_steps, mut their_steps, mut breakdown) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..args.train_steps.max(1) {
        let (s, phases) = ours.train_step()?;
        our_steps.push(s);
        breakdown.push(phases);
        if let Some(t) = twin.as_mut() {
            their_steps.push(t.time("train")?);
        }
    }
    for _ in 0..5 {
        ours.infer()?;
    }
    if let Some(t) = twin.as_mut() {
        for _ in 0..10 {
            t.time("infer")?;
        }
    }
    let (mut our_lat, mut their_lat) = (Vec::new(), Vec::new());
    for _ in 0..args.infer_runs.max(1) {
        our_lat.push(ours.infer()?);
        if let Some(t) = twin.as_mut() {
            their_lat.push(t.time("infer")?);
        }
    }
    let timings = PolicyTimings {
        params: config.param_count(),
        batch: args.batch,
        train_step_s: LatencyStats::of(&our_steps).median_s,
        train_steps_s: our_steps.clone(),
        breakdown,
        infer: LatencyStats::of(&our_lat),
    };
    outln!(
        "burn-flex: train step {:.3} s (median of {}), batch-1 inference median {:.2} ms, p90 {:.2} ms",
        timings.train_step_s,
        timings.train_steps_s.len(),
        timings.infer.median_s * 1e3,
        timings.infer.p90_s * 1e3
    );
    if let Some(b) = timings.breakdown.last() {
        outln!(
            "  where a step goes: forward+loss {:.3} s, backward {:.3} s, AdamW {:.3} s, EMA {:.3} s",
            b.forward_s,
            b.backward_s,
            b.optimizer_s,
            b.ema_s
        );
    }
    let mut torch = None;
    let (mut train_ratio, mut infer_ratio) = (None, None);
    if let Some(t) = twin.take() {
        let (train, infer) = (LatencyStats::of(&their_steps), LatencyStats::of(&their_lat));
        outln!(
            "{}: train step {:.3} s (median of {}), batch-1 inference median {:.2} ms, p90 {:.2} ms ({} parameters)",
            t.ready["framework"].as_str().unwrap_or("torch"),
            train.median_s,
            their_steps.len(),
            infer.median_s * 1e3,
            infer.p90_s * 1e3,
            t.ready["params"]
        );
        // paired_speedup(a, b) is the median of a_i / b_i: ours over theirs.
        train_ratio = crate::bench::paired_speedup(&our_steps, &their_steps);
        infer_ratio = crate::bench::paired_speedup(&our_lat, &their_lat);
        outln!(
            "ratios (ours / PyTorch, medians of paired per-step ratios): train step {:.2}×, batch-1 inference {:.2}×",
            train_ratio.unwrap_or(f64::NAN),
            infer_ratio.unwrap_or(f64::NAN)
        );
        torch = Some(serde_json::json!({
            "framework": t.ready["framework"],
            "params": t.ready["params"],
            "train_step_s": train.median_s,
            "train_steps_s": their_steps,
            "infer_median_s": infer.median_s,
            "infer_p90_s": infer.p90_s,
        }));
    }
    // The profile runs after the pairing: its read-backs per phase would slow the paired steps.
    let profile = if args.profile {
        drop(ours);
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
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "train_step_ratio": train_ratio,
                "infer_ratio": infer_ratio,
                "matmul_kernels": matmul_kernels(),
                "ours": timings,
                "profile": profile,
                "torch": torch,
                "threads": args.threads,
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}
