//! The FingerEye policy network: per-token tokenizers, NoEnc / FlatEnc / GroupEnc encoders, FlatDec / GroupDec
//! decoders over T_p learnable action queries, and the action head.
//!
//! Shapes: B batch, N tokens, T_p queries, d token width, H heads. Weights are initialised on the host from a
//! seeded ChaCha generator, so the same seed gives the same model on every backend and in every thread.

use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{DecoderKind, EncoderKind, GroupKind, NormPlacement, PolicyConfig};
use crate::error::{PolicyError, Result};

/// How to initialise a linear layer.
#[derive(Clone, Copy)]
enum Init {
    /// PyTorch's `nn.Linear` default: weight and bias U(−1/√in, 1/√in).
    Torch,
    /// Xavier-uniform weight, zero bias (the authors' Transformer core).
    Xavier,
}

/// Host-side random source for the initial weights.
struct Initializer<'a> {
    rng: ChaCha8Rng,
    device: &'a Device,
}

impl Initializer<'_> {
    fn uniform(&mut self, n: usize, bound: f32) -> Vec<f32> {
        (0..n)
            .map(|_| self.rng.random_range(-bound..=bound))
            .collect()
    }

    fn tensor<const D: usize>(&self, values: Vec<f32>, shape: [usize; D]) -> Param<Tensor<D>> {
        Param::from_tensor(Tensor::from_data(
            TensorData::new(values, shape),
            self.device,
        ))
    }

    fn linear(&mut self, d_in: usize, d_out: usize, init: Init) -> Linear {
        let (w, b) = match init {
            Init::Torch => {
                let k = 1.0 / (d_in as f32).sqrt();
                (self.uniform(d_in * d_out, k), self.uniform(d_out, k))
            }
            Init::Xavier => {
                let k = (6.0 / (d_in + d_out) as f32).sqrt();
                (self.uniform(d_in * d_out, k), vec![0.0; d_out])
            }
        };
        Linear {
            weight: self.tensor(w, [d_in, d_out]),
            bias: Some(self.tensor(b, [d_out])),
        }
    }

    fn layer_norm(&self, d: usize) -> LayerNorm {
        LayerNormConfig::new(d).init(self.device)
    }
}

/// A tokenizer MLP: Linear(in→h) [→ LayerNorm(h)] → GELU → Linear(h→d).
#[derive(Module, Debug)]
pub struct TokenMlp {
    l1: Linear,
    norm: Option<LayerNorm>,
    l2: Linear,
}

impl TokenMlp {
    /// `[B, in] → [B, d]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = self.l1.forward(x);
        if let Some(n) = &self.norm {
            h = n.forward(h);
        }
        self.l2.forward(gelu(h))
    }
}

/// Multi-head attention (separate Q, K, V, output projections, as PyTorch's `nn.MultiheadAttention`).
#[derive(Module, Debug)]
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    n_heads: usize,
}

impl Attention {
    fn new(init: &mut Initializer, d: usize, n_heads: usize) -> Self {
        Self {
            q: init.linear(d, d, Init::Xavier),
            k: init.linear(d, d, Init::Xavier),
            v: init.linear(d, d, Init::Xavier),
            o: init.linear(d, d, Init::Xavier),
            n_heads,
        }
    }

    /// Queries `[B, Tq, d]` (or `[1, Tq, d]`, the same queries for every sample) attend to `kv`
    /// `[B, Tk, d]`; returns the output `[B, Tq, d]` and the attention weights `[B, H, Tq, Tk]` (rows sum
    /// to 1).
    pub fn forward(&self, xq: Tensor<3>, kv: Tensor<3>) -> (Tensor<3>, Tensor<4>) {
        let [_, tq, d] = xq.dims();
        let [b, tk, _] = kv.dims();
        let h = self.n_heads;
        let dk = d / h;
        if tk == 1 {
            // Implementation note: over a single key the softmax is exactly 1, so every query receives
            // O(V(kv)): the query and key projections cannot matter (their gradients are zero) and the output
            // projection runs on one row per sample instead of T_q. Same function, fewer FLOPs (GroupDec's
            // wrist and proprio groups are single tokens).
            let out = self.o.forward(self.v.forward(kv)).repeat_dim(1, tq);
            let w = Tensor::<4>::ones([b, h, tq, 1], &out.device());
            return (out, w);
        }
        let bq = xq.dims()[0];
        let q = self.q.forward(xq).reshape([bq, tq, h, dk]).swap_dims(1, 2);
        let q = if bq == b { q } else { q.repeat_dim(0, b) };
        let k = self
            .k
            .forward(kv.clone())
            .reshape([b, tk, h, dk])
            .swap_dims(1, 2);
        let v = self.v.forward(kv).reshape([b, tk, h, dk]).swap_dims(1, 2);
        let scores = q
            .matmul(k.swap_dims(2, 3))
            .mul_scalar(1.0 / (dk as f64).sqrt());
        let w = softmax(scores, 3);
        let ctx = w.clone().matmul(v).swap_dims(1, 2).reshape([b, tq, d]);
        (self.o.forward(ctx), w)
    }
}

/// The position-wise feed-forward block Linear(d→f) → GELU → Linear(f→d).
#[derive(Module, Debug)]
pub struct FeedForward {
    l1: Linear,
    l2: Linear,
}

impl FeedForward {
    fn new(init: &mut Initializer, d: usize, f: usize) -> Self {
        Self {
            l1: init.linear(d, f, Init::Xavier),
            l2: init.linear(f, d, Init::Xavier),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.l2.forward(gelu(self.l1.forward(x)))
    }
}

/// One Transformer encoder layer (self-attention, FFN), post- or pre-norm.
#[derive(Module, Debug)]
pub struct EncoderLayer {
    attn: Attention,
    ffn: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    pre_norm: bool,
}

impl EncoderLayer {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        if self.pre_norm {
            let h = self.norm1.forward(x.clone());
            let x = x + self.attn.forward(h.clone(), h).0;
            let h = self.norm2.forward(x.clone());
            x.clone() + self.ffn.forward(h)
        } else {
            let x = self
                .norm1
                .forward(x.clone() + self.attn.forward(x.clone(), x).0);
            self.norm2.forward(x.clone() + self.ffn.forward(x))
        }
    }
}

/// A stack of encoder layers (plus a final LayerNorm when pre-norm).
#[derive(Module, Debug)]
pub struct EncoderStack {
    layers: Vec<EncoderLayer>,
    final_norm: Option<LayerNorm>,
}

impl EncoderStack {
    fn new(init: &mut Initializer, c: &PolicyConfig) -> Self {
        let m = &c.model;
        let pre = m.norm == NormPlacement::Pre;
        Self {
            layers: (0..m.enc_layers)
                .map(|_| EncoderLayer {
                    attn: Attention::new(init, m.d_model, m.n_heads),
                    ffn: FeedForward::new(init, m.d_model, m.enc_ffn_dim),
                    norm1: init.layer_norm(m.d_model),
                    norm2: init.layer_norm(m.d_model),
                    pre_norm: pre,
                })
                .collect(),
            final_norm: pre.then(|| init.layer_norm(m.d_model)),
        }
    }

    /// `[B, n, d] → [B, n, d]`.
    pub fn forward(&self, mut x: Tensor<3>) -> Tensor<3> {
        for l in &self.layers {
            x = l.forward(x);
        }
        match &self.final_norm {
            Some(n) => n.forward(x),
            None => x,
        }
    }
}

/// What a decoder pass records for the diagnostics.
#[derive(Debug, Default)]
pub struct DecoderTrace {
    /// Per layer, per cross-attention: weights `[B, H, T_p, n_tokens of that context]`.
    pub cross_weights: Vec<Vec<Tensor<4>>>,
    /// Per layer, per cross-attention: its residual update `[B, T_p, d]` (before the mean over groups).
    pub cross_updates: Vec<Vec<Tensor<3>>>,
}

/// One decoder layer: self-attention over the queries, cross-attention(s) to the context, FFN.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    self_attn: Attention,
    cross: Vec<Attention>,
    ffn: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
    pre_norm: bool,
}

impl DecoderLayer {
    /// `h` `[B, T_p, d]`, or `[1, T_p, d]` when every sample's queries are the same (the first layer's
    /// learned queries); `contexts`: one per cross-attention (FlatDec: one, all tokens; GroupDec: one per
    /// group), each `[batch, n, d]`. Returns `[batch, T_p, d]`.
    fn forward(
        &self,
        h: Tensor<3>,
        contexts: &[Tensor<3>],
        batch: usize,
        trace: Option<&mut DecoderTrace>,
    ) -> Tensor<3> {
        // Self-attention mixes only the queries, so on batch-independent queries it is batch-independent
        // too and runs once instead of per sample (the first layer: about 7 % of a paper-size training
        // step); the samples part at the cross-attentions.
        let (h, q) = self.self_attention(h);
        self.cross_and_ffn(h, q, contexts, batch, trace)
    }

    /// Self-attention over the queries: the residual stream and the cross-attentions' queries.
    fn self_attention(&self, h: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        if self.pre_norm {
            let n = self.norm1.forward(h.clone());
            let h = h + self.self_attn.forward(n.clone(), n).0;
            let q = self.norm2.forward(h.clone());
            (h, q)
        } else {
            let h = self
                .norm1
                .forward(h.clone() + self.self_attn.forward(h.clone(), h).0);
            (h.clone(), h)
        }
    }

    /// Cross-attention(s) to the context, their mean update, FFN.
    fn cross_and_ffn(
        &self,
        h: Tensor<3>,
        q: Tensor<3>,
        contexts: &[Tensor<3>],
        batch: usize,
        trace: Option<&mut DecoderTrace>,
    ) -> Tensor<3> {
        let mut updates = Vec::with_capacity(self.cross.len());
        let mut weights = Vec::with_capacity(self.cross.len());
        for (attn, z) in self.cross.iter().zip(contexts) {
            let (u, w) = attn.forward(q.clone(), z.clone());
            updates.push(u);
            weights.push(w);
        }
        let m = updates.len();
        if let Some(t) = trace {
            t.cross_updates.push(updates.clone());
            t.cross_weights.push(weights);
        }
        let h = if h.dims()[0] == batch {
            h
        } else {
            h.repeat_dim(0, batch)
        };
        let mut sum = updates
            .into_iter()
            .reduce(|a, b| a + b)
            .unwrap_or_else(|| h.zeros_like());
        if m > 1 {
            sum = sum.div_scalar(m as f64);
        }
        if self.pre_norm {
            let h = h + sum;
            let n = self.norm3.forward(h.clone());
            h + self.ffn.forward(n)
        } else {
            let h = self.norm2.forward(h + sum);
            self.norm3.forward(h.clone() + self.ffn.forward(h))
        }
    }
}

/// Token layout of a configuration: which group and camera each token belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct TokenLayout {
    /// Per token: its input width.
    pub input_dims: Vec<usize>,
    /// Per token: index into the camera-identity table, for camera tokens.
    pub camera: Vec<Option<usize>>,
    /// Per group: its token range.
    pub group_ranges: Vec<std::ops::Range<usize>>,
    /// Per group: its name.
    pub group_names: Vec<String>,
}

impl TokenLayout {
    /// The layout of `c`'s groups.
    pub fn of(c: &PolicyConfig) -> Self {
        let mut input_dims = Vec::new();
        let mut camera = Vec::new();
        let mut group_ranges = Vec::new();
        let mut cam = 0;
        for g in &c.groups {
            let start = input_dims.len();
            for d in g.token_input_dims(c.model.summary_dim) {
                input_dims.push(d);
                if g.kind == GroupKind::Camera {
                    camera.push(Some(cam));
                    cam += 1;
                } else {
                    camera.push(None);
                }
            }
            group_ranges.push(start..input_dims.len());
        }
        Self {
            input_dims,
            camera,
            group_ranges,
            group_names: c.groups.iter().map(|g| g.name.clone()).collect(),
        }
    }
}

/// The policy network.
#[derive(Module, Debug)]
pub struct Policy {
    tokenizers: Vec<TokenMlp>,
    camera_embed: Option<Param<Tensor<2>>>,
    encoders: Vec<EncoderStack>,
    queries: Param<Tensor<2>>,
    decoder: Vec<DecoderLayer>,
    final_norm: LayerNorm,
    head1: Linear,
    head2: Linear,
    #[module(skip)]
    layout: TokenLayout,
    #[module(skip)]
    encoder_kind: EncoderKind,
    #[module(skip)]
    decoder_kind: DecoderKind,
    /// Per group: index into `encoders` (GroupEnc), or None for the identity.
    #[module(skip)]
    group_encoder: Vec<Option<usize>>,
}

impl Policy {
    /// Builds the network of `config` with weights drawn from `seed`, on `device`.
    pub fn new(config: &PolicyConfig, seed: u64, device: &Device) -> Result<Self> {
        config.validate()?;
        let m = &config.model;
        let d = m.d_model;
        let mut init = Initializer {
            rng: ChaCha8Rng::seed_from_u64(seed),
            device,
        };
        let layout = TokenLayout::of(config);
        let mut tokenizers = Vec::new();
        for g in &config.groups {
            let hidden = if g.is_summary() {
                m.camera_hidden
            } else {
                m.vector_hidden
            };
            for i in g.token_input_dims(m.summary_dim) {
                tokenizers.push(TokenMlp {
                    l1: init.linear(i, hidden, Init::Torch),
                    norm: m.tokenizer_layer_norm.then(|| init.layer_norm(hidden)),
                    l2: init.linear(hidden, d, Init::Torch),
                });
            }
        }
        let n_cam = config.num_cameras();
        let camera_embed = (n_cam > 0).then(|| {
            // nn.Embedding default: N(0, 1); a uniform of the same variance keeps it host-seeded and simple.
            let v = init.uniform(n_cam * d, 3f32.sqrt());
            init.tensor(v, [n_cam, d])
        });
        let mut encoders = Vec::new();
        let mut group_encoder = vec![None; config.groups.len()];
        match m.encoder {
            EncoderKind::NoEnc => {}
            EncoderKind::FlatEnc => encoders.push(EncoderStack::new(&mut init, config)),
            EncoderKind::GroupEnc => {
                for (gi, r) in layout.group_ranges.iter().enumerate() {
                    if r.len() >= 2 {
                        group_encoder[gi] = Some(encoders.len());
                        encoders.push(EncoderStack::new(&mut init, config));
                    }
                }
            }
        }
        let n_cross = match m.decoder {
            DecoderKind::FlatDec => 1,
            DecoderKind::GroupDec => config.groups.len(),
        };
        let pre = m.norm == NormPlacement::Pre;
        let decoder = (0..m.dec_layers)
            .map(|_| DecoderLayer {
                self_attn: Attention::new(&mut init, d, m.n_heads),
                cross: (0..n_cross)
                    .map(|_| Attention::new(&mut init, d, m.n_heads))
                    .collect(),
                ffn: FeedForward::new(&mut init, d, m.dec_ffn_dim),
                norm1: init.layer_norm(d),
                norm2: init.layer_norm(d),
                norm3: init.layer_norm(d),
                pre_norm: pre,
            })
            .collect();
        let q = init.uniform(m.horizon * d, 3f32.sqrt());
        let queries = init.tensor(q, [m.horizon, d]);
        Ok(Self {
            tokenizers,
            camera_embed,
            encoders,
            queries,
            decoder,
            final_norm: init.layer_norm(d),
            head1: init.linear(d, m.head_hidden, Init::Torch),
            head2: init.linear(m.head_hidden, m.action_dim, Init::Torch),
            layout,
            encoder_kind: m.encoder,
            decoder_kind: m.decoder,
            group_encoder,
        })
    }

    /// The token layout.
    pub fn layout(&self) -> &TokenLayout {
        &self.layout
    }

    /// The decoder interface.
    pub fn decoder_kind(&self) -> DecoderKind {
        self.decoder_kind
    }

    /// Checks the inputs against the layout: one `[B, in_dim]` tensor per token.
    fn check_inputs(&self, tokens: &[Tensor<2>]) -> Result<usize> {
        let l = &self.layout;
        if tokens.len() != l.input_dims.len() {
            return Err(PolicyError::Input(format!(
                "{} token inputs given, the configuration has {}",
                tokens.len(),
                l.input_dims.len()
            )));
        }
        let b = tokens.first().map(|t| t.dims()[0]).unwrap_or(0);
        for (i, (t, &d)) in tokens.iter().zip(&l.input_dims).enumerate() {
            let [tb, td] = t.dims();
            if td != d || tb != b {
                return Err(PolicyError::Input(format!(
                    "token {i} has shape [{tb}, {td}], expected [{b}, {d}]"
                )));
            }
        }
        if b == 0 {
            return Err(PolicyError::Input("empty batch".into()));
        }
        Ok(b)
    }

    /// Tokens `U` `[B, N, d]` from the per-token inputs.
    pub fn tokenize(&self, tokens: Vec<Tensor<2>>) -> Tensor<3> {
        let mut us = Vec::with_capacity(tokens.len());
        for (i, (x, mlp)) in tokens.into_iter().zip(&self.tokenizers).enumerate() {
            let mut u = mlp.forward(x);
            if let (Some(Some(c)), Some(e)) = (self.layout.camera.get(i), &self.camera_embed) {
                let row = e.val().narrow(0, *c, 1);
                u = u + row;
            }
            us.push(u);
        }
        Tensor::stack(us, 1)
    }

    /// The encoded context `Z` `[B, N, d]`.
    pub fn encode(&self, u: Tensor<3>) -> Tensor<3> {
        match self.encoder_kind {
            EncoderKind::NoEnc => u,
            EncoderKind::FlatEnc => match self.encoders.first() {
                Some(e) => e.forward(u),
                None => u,
            },
            EncoderKind::GroupEnc => {
                let parts: Vec<Tensor<3>> = self
                    .layout
                    .group_ranges
                    .iter()
                    .zip(&self.group_encoder)
                    .map(|(r, e)| {
                        let part = u.clone().slice([0..u.dims()[0], r.clone()]);
                        match e.and_then(|i| self.encoders.get(i)) {
                            Some(enc) => enc.forward(part),
                            None => part,
                        }
                    })
                    .collect();
                if parts.len() == 1 {
                    parts.into_iter().next().unwrap_or(u)
                } else {
                    Tensor::cat(parts, 1)
                }
            }
        }
    }

    /// Decoded action features `[B, T_p, d]` from the context, recording the cross-attentions in `trace`.
    pub fn decode(&self, z: Tensor<3>, mut trace: Option<&mut DecoderTrace>) -> Tensor<3> {
        let b = z.dims()[0];
        let contexts: Vec<Tensor<3>> = match self.decoder_kind {
            DecoderKind::FlatDec => vec![z],
            DecoderKind::GroupDec => self
                .layout
                .group_ranges
                .iter()
                .map(|r| z.clone().slice([0..b, r.clone()]))
                .collect(),
        };
        // The learned queries, the same for every sample: the first layer broadcasts them (see
        // `DecoderLayer::forward`).
        let mut h = self.queries.val().unsqueeze_dim::<3>(0);
        for l in &self.decoder {
            h = l.forward(h, &contexts, b, trace.as_deref_mut());
        }
        let h = if h.dims()[0] == b {
            h
        } else {
            h.repeat_dim(0, b)
        };
        self.final_norm.forward(h)
    }

    /// Normalised action chunk `[B, T_p, d_a]` from one `[B, in_dim]` input per token (token order of the
    /// configuration's groups and members).
    pub fn forward(&self, tokens: Vec<Tensor<2>>) -> Result<Tensor<3>> {
        self.forward_traced(tokens, None)
    }

    /// [`Policy::forward`], recording the decoder's cross-attention in `trace`.
    pub fn forward_traced(
        &self,
        tokens: Vec<Tensor<2>>,
        trace: Option<&mut DecoderTrace>,
    ) -> Result<Tensor<3>> {
        self.check_inputs(&tokens)?;
        let u = self.tokenize(tokens);
        let z = self.encode(u);
        let h = self.decode(z, trace);
        Ok(self.head(h))
    }

    /// The action head: normalised actions `[B, T_p, d_a]` from the decoded features `[B, T_p, d]`.
    pub fn head(&self, h: Tensor<3>) -> Tensor<3> {
        self.head2.forward(gelu(self.head1.forward(h)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first decoder layer on the batch-independent queries once gives what it gives on the queries
    /// repeated per sample (the old computation), with the same weights' gradients.
    #[test]
    fn batch_independent_first_layer_matches_per_sample_queries() {
        for norm in [NormPlacement::Post, NormPlacement::Pre] {
            first_layer_case(norm);
        }
    }

    fn first_layer_case(norm: NormPlacement) {
        let mut c = PolicyConfig::quick();
        c.model.decoder = DecoderKind::GroupDec;
        c.model.norm = norm;
        let device = Device::flex().autodiff();
        let policy = Policy::new(&c, 5, &device).expect("model");
        let n = policy.layout().input_dims.len();
        let d = c.model.d_model;
        let b = 3;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let z = Tensor::<3>::from_data(
            TensorData::new(
                (0..b * n * d)
                    .map(|_| rng.random_range(-1.0f32..1.0))
                    .collect::<Vec<f32>>(),
                [b, n, d],
            ),
            &device,
        );
        let contexts: Vec<Tensor<3>> = policy
            .layout()
            .group_ranges
            .iter()
            .map(|r| z.clone().slice([0..b, r.clone()]))
            .collect();
        let fast = policy.decode(z.clone(), None);
        let mut h = policy.queries.val().unsqueeze_dim::<3>(0).repeat_dim(0, b);
        for l in &policy.decoder {
            h = l.forward(h, &contexts, b, None);
        }
        let slow = policy.final_norm.forward(h);
        assert_eq!(fast.dims(), [b, c.model.horizon, d]);
        let close = |x: Vec<f32>, y: Vec<f32>, what: &str| {
            assert_eq!(x.len(), y.len());
            let worst = x
                .iter()
                .zip(&y)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(worst < 1e-5, "{norm:?}, {what}: differ by {worst}");
        };
        let grad_of = |out: Tensor<3>| {
            let grads = out.sum().backward();
            policy
                .queries
                .val()
                .grad(&grads)
                .expect("the queries have a gradient")
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32")
        };
        close(
            fast.clone().into_data().try_to_vec::<f32>().expect("f32"),
            slow.clone().into_data().try_to_vec::<f32>().expect("f32"),
            "outputs",
        );
        close(grad_of(fast), grad_of(slow), "the queries' gradients");
    }

    /// The single-key shortcut computes the same function as full attention (a context of the same token
    /// twice has weights ½, ½ and hence the same output).
    #[test]
    fn single_token_attention_shortcut_matches_full_attention() {
        let device = Device::flex();
        let mut init = Initializer {
            rng: ChaCha8Rng::seed_from_u64(3),
            device: &device,
        };
        let attn = Attention::new(&mut init, 8, 2);
        let q = Tensor::<3>::from_data(
            TensorData::new(init.uniform(2 * 5 * 8, 1.0), [2, 5, 8]),
            &device,
        );
        let z = Tensor::<3>::from_data(
            TensorData::new(init.uniform(2 * 8, 1.0), [2, 1, 8]),
            &device,
        );
        let (one, w1) = attn.forward(q.clone(), z.clone());
        let (two, w2) = attn.forward(q, Tensor::cat(vec![z.clone(), z], 1));
        assert_eq!(w1.dims(), [2, 2, 5, 1]);
        assert_eq!(w2.dims(), [2, 2, 5, 2]);
        let a = one.into_data().try_to_vec::<f32>().expect("f32");
        let b = two.into_data().try_to_vec::<f32>().expect("f32");
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }
}
