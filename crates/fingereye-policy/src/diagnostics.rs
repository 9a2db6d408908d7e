//! Decoder attention diagnostics (the paper's Table A): for flat decoders, the mean cross-attention mass per
//! group over action queries, layers and heads, and each group's "win rate" (the share of action-query
//! samples where that group gets the largest mass); for group decoders, the mean L2 norm of each group's
//! cross-attention residual update.

use burn::tensor::Device;
use serde::Serialize;

use crate::config::{DecoderKind, PolicyConfig};
use crate::data::{make_batch, SampleSource};
use crate::error::{PolicyError, Result};
use crate::model::{DecoderTrace, Policy};

/// Flat-decoder attention statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlatAttention {
    /// Per group: mean attention mass (fractions, summing to 1 over the groups).
    pub mass: Vec<f64>,
    /// Per group: share of (sample, query) pairs where that group has the largest mass (averaged over
    /// layers and heads first).
    pub win_rate: Vec<f64>,
    /// Per group: its share of tokens (the token-uniform reference mass).
    pub uniform_mass: Vec<f64>,
}

/// Group-decoder residual-update statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupUpdates {
    /// Per group: mean L2 norm of its cross-attention update over samples, queries and layers.
    pub update_norm: Vec<f64>,
    /// Per group: `update_norm` as a fraction of their sum.
    pub share: Vec<f64>,
}

/// The diagnostic table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttentionDiagnostics {
    /// Variant name, e.g. `NoEnc+FDec`.
    pub variant: String,
    /// Group names.
    pub groups: Vec<String>,
    /// Observations used.
    pub samples: usize,
    /// Flat decoders.
    pub flat: Option<FlatAttention>,
    /// Group decoders.
    pub group: Option<GroupUpdates>,
    /// Win rate of the group named `proprio` (flat decoders with such a group).
    pub proprio_win_rate: Option<f64>,
}

fn host(t: burn::tensor::Tensor<4>) -> Result<(Vec<f32>, [usize; 4])> {
    let dims = t.dims();
    let v = t
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| PolicyError::TensorRead {
            what: "reading attention weights",
            source: Box::new(e),
        })?;
    Ok((v, dims))
}

/// Aggregates a decoder's cross-attention over batches of observations: from validation windows
/// ([`diagnose`]) or from the replanning steps of rollouts (the paper's Table A is measured there).
#[derive(Debug, Clone)]
pub struct AttentionAccumulator {
    layout: crate::model::TokenLayout,
    decoder: DecoderKind,
    variant: String,
    mass: Vec<f64>,
    wins: Vec<usize>,
    pairs: usize,
    norm: Vec<f64>,
    norm_count: usize,
    samples: usize,
}

impl AttentionAccumulator {
    /// An empty accumulator for `model` (configured by `config`).
    pub fn new(model: &Policy, config: &PolicyConfig) -> Self {
        let layout = model.layout().clone();
        let n_groups = layout.group_ranges.len();
        Self {
            layout,
            decoder: model.decoder_kind(),
            variant: config.model.variant_name(),
            mass: vec![0.0; n_groups],
            wins: vec![0; n_groups],
            pairs: 0,
            norm: vec![0.0; n_groups],
            norm_count: 0,
            samples: 0,
        }
    }

    /// Adds the trace of one forward pass over `batch` observations.
    pub fn add(&mut self, trace: DecoderTrace, batch: usize) -> Result<()> {
        let n_groups = self.layout.group_ranges.len();
        self.samples += batch;
        match self.decoder {
            DecoderKind::FlatDec => {
                // Per (b, q): group masses averaged over layers and heads.
                let layers = trace.cross_weights.len().max(1);
                let mut acc: Vec<f64> = Vec::new();
                let mut shape = (0, 0);
                for layer in trace.cross_weights {
                    for w in layer {
                        let (v, [b, h, tq, tk]) = host(w)?;
                        shape = (b, tq);
                        if acc.is_empty() {
                            acc = vec![0.0; b * tq * n_groups];
                        }
                        for bi in 0..b {
                            for hi in 0..h {
                                for qi in 0..tq {
                                    let row = &v[((bi * h + hi) * tq + qi) * tk..][..tk];
                                    for (g, r) in self.layout.group_ranges.iter().enumerate() {
                                        let s: f32 = row[r.clone()].iter().sum();
                                        acc[(bi * tq + qi) * n_groups + g] +=
                                            s as f64 / (h * layers) as f64;
                                    }
                                }
                            }
                        }
                    }
                }
                let (b, tq) = shape;
                for p in 0..b * tq {
                    let row = &acc[p * n_groups..(p + 1) * n_groups];
                    for g in 0..n_groups {
                        self.mass[g] += row[g];
                    }
                    let best = (0..n_groups)
                        .max_by(|&x, &y| row[x].total_cmp(&row[y]))
                        .unwrap_or(0);
                    self.wins[best] += 1;
                    self.pairs += 1;
                }
            }
            DecoderKind::GroupDec => {
                for layer in trace.cross_updates {
                    for (g, u) in layer.into_iter().enumerate() {
                        let [b, tq, _] = u.dims();
                        let norms = u.square().sum_dim(2).sqrt();
                        let v = norms.into_data().try_to_vec::<f32>().map_err(|e| {
                            PolicyError::TensorRead {
                                what: "reading updates",
                                source: Box::new(e),
                            }
                        })?;
                        if let Some(acc) = self.norm.get_mut(g) {
                            *acc += v.iter().map(|&x| x as f64).sum::<f64>();
                        }
                        if g == 0 {
                            self.norm_count += b * tq;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Observations added so far.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The table of everything added.
    pub fn finish(&self) -> AttentionDiagnostics {
        let n_tokens = self.layout.input_dims.len() as f64;
        let uniform_mass = self
            .layout
            .group_ranges
            .iter()
            .map(|r| r.len() as f64 / n_tokens)
            .collect();
        let (flat, group) = match self.decoder {
            DecoderKind::FlatDec => {
                let p = self.pairs.max(1) as f64;
                (
                    Some(FlatAttention {
                        mass: self.mass.iter().map(|m| m / p).collect(),
                        win_rate: self.wins.iter().map(|&w| w as f64 / p).collect(),
                        uniform_mass,
                    }),
                    None,
                )
            }
            DecoderKind::GroupDec => {
                let c = self.norm_count.max(1) as f64;
                let update_norm: Vec<f64> = self.norm.iter().map(|x| x / c).collect();
                let total: f64 = update_norm.iter().sum::<f64>().max(f64::MIN_POSITIVE);
                let share = update_norm.iter().map(|x| x / total).collect();
                (None, Some(GroupUpdates { update_norm, share }))
            }
        };
        let proprio_win_rate = flat.as_ref().and_then(|f| {
            self.layout
                .group_names
                .iter()
                .position(|g| g == "proprio")
                .map(|i| f.win_rate[i])
        });
        AttentionDiagnostics {
            variant: self.variant.clone(),
            groups: self.layout.group_names.clone(),
            samples: self.samples,
            flat,
            group,
            proprio_win_rate,
        }
    }
}

/// Runs `model` over (at most `max_samples` of) `data` and aggregates its decoder's cross-attention.
pub fn diagnose(
    model: &Policy,
    config: &PolicyConfig,
    data: &dyn SampleSource,
    max_samples: usize,
    device: &Device,
) -> Result<AttentionDiagnostics> {
    let n = data.len().min(max_samples);
    if n == 0 {
        return Err(PolicyError::Input("no samples to diagnose".into()));
    }
    let bs = config.train.batch_size.clamp(1, 64);
    let mut acc = AttentionAccumulator::new(model, config);
    let mut start = 0;
    while start < n {
        let end = (start + bs).min(n);
        let samples = (start..end)
            .map(|i| data.sample(i))
            .collect::<Result<Vec<_>>>()?;
        let batch = make_batch(config, &samples, device)?;
        let mut trace = DecoderTrace::default();
        model.forward_traced(batch.tokens, Some(&mut trace))?;
        acc.add(trace, end - start)?;
        start = end;
    }
    Ok(acc.finish())
}

impl AttentionDiagnostics {
    /// The table as text (percentages), one row per group.
    pub fn table(&self) -> String {
        let mut s = format!("{} over {} observations\n", self.variant, self.samples);
        if let Some(f) = &self.flat {
            s.push_str(&format!(
                "{:<12} {:>9} {:>9} {:>11}\n",
                "group", "mass %", "win %", "uniform %"
            ));
            for (i, g) in self.groups.iter().enumerate() {
                s.push_str(&format!(
                    "{:<12} {:>9.1} {:>9.1} {:>11.1}\n",
                    g,
                    100.0 * f.mass[i],
                    100.0 * f.win_rate[i],
                    100.0 * f.uniform_mass[i]
                ));
            }
        }
        if let Some(gu) = &self.group {
            s.push_str(&format!(
                "{:<12} {:>12} {:>9}\n",
                "group", "update norm", "share %"
            ));
            for (i, g) in self.groups.iter().enumerate() {
                s.push_str(&format!(
                    "{:<12} {:>12.4} {:>9.1}\n",
                    g,
                    gu.update_norm[i],
                    100.0 * gu.share[i]
                ));
            }
        }
        s
    }
}
