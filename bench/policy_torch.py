#!/usr/bin/env python3
"""PyTorch twin of the fingereye policy, for `fingereye bench policy` only (never part of CI).

Same architecture and shapes as crates/fingereye-policy (GEnc+GDec by default, post-norm): per-camera
Linear(D->1024)-LN-GELU-Linear(->512) + camera embedding, proprio Linear(ds->512)-LN-GELU-Linear(->512),
GroupEnc (4 post-LN layers) over the fingertip group, GroupDec (4 layers: self-attn, one cross-attn per group,
mean of the updates, FFN), final LN, head 512->256->d_a. Times one training step (forward, masked L1,
backward, AdamW) at --batch and batch-1 inference; prints one JSON line.

With --serve it times one thing per request instead, so that `fingereye bench policy` can alternate its
own steps with these: after a first line {"ready": true, ...} it reads lines from stdin, "train" (one
training step), "infer" (one batch-1 inference) or "quit", and answers each with one JSON line
{"train_s": s} or {"infer_s": s}.
"""
import argparse
import json
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Attn(nn.Module):
    def __init__(self, d, h):
        super().__init__()
        self.h = h
        self.q, self.k, self.v, self.o = (nn.Linear(d, d) for _ in range(4))

    def forward(self, xq, kv):
        b, tq, d = xq.shape
        tk = kv.shape[1]
        h, dk = self.h, d // self.h
        q = self.q(xq).view(b, tq, h, dk).transpose(1, 2)
        k = self.k(kv).view(b, tk, h, dk).transpose(1, 2)
        v = self.v(kv).view(b, tk, h, dk).transpose(1, 2)
        w = torch.softmax(q @ k.transpose(2, 3) / dk ** 0.5, dim=-1)
        return self.o((w @ v).transpose(1, 2).reshape(b, tq, d)), w


class Ffn(nn.Module):
    def __init__(self, d, f):
        super().__init__()
        self.l1, self.l2 = nn.Linear(d, f), nn.Linear(f, d)

    def forward(self, x):
        return self.l2(F.gelu(self.l1(x)))


class EncLayer(nn.Module):
    def __init__(self, d, h, f):
        super().__init__()
        self.attn, self.ffn = Attn(d, h), Ffn(d, f)
        self.n1, self.n2 = nn.LayerNorm(d), nn.LayerNorm(d)

    def forward(self, x):
        x = self.n1(x + self.attn(x, x)[0])
        return self.n2(x + self.ffn(x))


class DecLayer(nn.Module):
    def __init__(self, d, h, f, n_cross):
        super().__init__()
        self.sa = Attn(d, h)
        self.cross = nn.ModuleList(Attn(d, h) for _ in range(n_cross))
        self.ffn = Ffn(d, f)
        self.n1, self.n2, self.n3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)

    def forward(self, h, ctxs):
        h = self.n1(h + self.sa(h, h)[0])
        ups, ws = zip(*(a(h, z) for a, z in zip(self.cross, ctxs)))
        h = self.n2(h + sum(ups) / len(ups))
        return self.n3(h + self.ffn(h)), ws


class Mlp(nn.Module):
    def __init__(self, i, hid, d):
        super().__init__()
        self.l1, self.n, self.l2 = nn.Linear(i, hid), nn.LayerNorm(hid), nn.Linear(hid, d)

    def forward(self, x):
        return self.l2(F.gelu(self.n(self.l1(x))))


class Policy(nn.Module):
    def __init__(self, D=1280, n_fe=4, ds=8, d=512, h=16, f=2048, le=4, ld=4, tp=16, da=8):
        super().__init__()
        self.n_fe = n_fe
        self.cams = nn.ModuleList(Mlp(D, 1024, d) for _ in range(n_fe + 1))
        self.cam_emb = nn.Parameter(torch.randn(n_fe + 1, d))
        self.prop = Mlp(ds, 512, d)
        self.enc = nn.ModuleList(EncLayer(d, h, f) for _ in range(le))
        self.queries = nn.Parameter(torch.randn(tp, d))
        self.dec = nn.ModuleList(DecLayer(d, h, f, 3) for _ in range(ld))
        self.norm = nn.LayerNorm(d)
        self.h1, self.h2 = nn.Linear(d, 256), nn.Linear(256, da)

    def forward(self, cams, prop):
        u = [m(x) + self.cam_emb[i] for i, (m, x) in enumerate(zip(self.cams, cams))]
        fe = torch.stack(u[: self.n_fe], 1)
        for l in self.enc:
            fe = l(fe)
        ctxs = [fe, u[self.n_fe].unsqueeze(1), self.prop(prop).unsqueeze(1)]
        hq = self.queries.unsqueeze(0).expand(prop.shape[0], -1, -1)
        weights = []
        for l in self.dec:
            hq, ws = l(hq, ctxs)
            weights.append(ws)
        return self.h2(F.gelu(self.h1(self.norm(hq)))), weights


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--train-steps", type=int, default=5)
    ap.add_argument("--infer-runs", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--summary-dim", type=int, default=1280)
    ap.add_argument("--serve", action="store_true", help="time one step per stdin request")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.set_num_interop_threads(1)
    torch.manual_seed(0)
    m = Policy(D=a.summary_dim)
    n_params = sum(p.numel() for p in m.parameters())
    opt = torch.optim.AdamW(m.parameters(), lr=1e-4, betas=(0.95, 0.999), eps=1e-8, weight_decay=1e-6)
    b = a.batch
    cams = [torch.randn(b, a.summary_dim) for _ in range(5)]
    prop = torch.randn(b, 8)
    target = torch.randn(b, 16, 8)
    mask = torch.ones(b, 16, 1)
    c1 = [x[:1] for x in cams]
    p1 = prop[:1]

    def train_step():
        m.train()
        t0 = time.perf_counter()
        pred, _ = m(cams, prop)
        loss = ((pred - target).abs() * mask).sum() / (mask.sum() * 8)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0

    def infer():
        m.eval()
        with torch.inference_mode():
            t0 = time.perf_counter()
            out, _ = m(c1, p1)
            out = out.numpy().copy()
            return time.perf_counter() - t0

    framework = f"torch {torch.__version__}"
    if a.serve:
        print(json.dumps({"ready": True, "framework": framework, "threads": a.threads,
                          "params": n_params, "batch": b,
                          "cpu_capability": torch.backends.cpu.get_cpu_capability()}), flush=True)
        for line in sys.stdin:
            cmd = line.strip()
            if cmd == "train":
                print(json.dumps({"train_s": train_step()}), flush=True)
            elif cmd == "infer":
                print(json.dumps({"infer_s": infer()}), flush=True)
            elif cmd == "quit":
                break
            else:
                print(json.dumps({"error": f"unknown request {cmd!r}"}), flush=True)
        return
    times = []
    for i in range(a.train_steps + 2):
        t = train_step()
        if i >= 2:
            times.append(t)
    lat = []
    for i in range(a.infer_runs + 10):
        t = infer()
        if i >= 10:
            lat.append(t)
    print(json.dumps({
        "framework": framework,
        "threads": a.threads,
        "params": n_params,
        "batch": b,
        "train_step_s": statistics.median(times),
        "infer_median_s": statistics.median(lat),
        "infer_p90_s": sorted(lat)[int(0.9 * (len(lat) - 1))],
    }))


if __name__ == "__main__":
    main()
