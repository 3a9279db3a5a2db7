#!/usr/bin/env python3
"""The PyTorch mirror of `policy bench train`: the same network, data,
objective and optimiser, timed the same way, for the side-by-side figure of
scripts/train-vs-pytorch.sh. Not run in CI (it needs torch:
`pip install torch`).

The network (crates/mcf_proto, `bench::training_throughput`):
  backbone  state 40 + task embedding 16 (3 tasks) -> 256 -> 256, ReLU
  mlp head  one linear layer 256 -> H*A*7 (H = 8 steps, A = 2 arms)
  full head frame MLP 256 -> 64 -> A*6 (+ the identity 6D; Gram-Schmidt,
            columns); two prototype dictionaries (K = 16, 3 x d, d = 3),
            gates 256 -> H*A*K (softmax), scales 256 -> H*A*d; a rest
            layer 256 -> H*A*1; the local increments turned by R_t
  loss      per arm and step: L1 of the translation error + SmoothL1
            (beta = 1) of the rotation error + L1 of the rest, mean; full
            head + 0.01 * per-prototype L_ortho of both dictionaries
            + 0.1 * L_smooth between the batch's two halves
  optimiser AdamW (beta 0.9/0.999, eps 1e-8, weight decay 1e-4), lr 1e-3
  data      8 fixed batches of uniform(-1, 1) states and targets, random
            task indices; 10 untimed steps, then STEPS timed ones

Usage: train_pytorch.py [--steps N] [--batch-size B] [--threads T]
                        [--head mlp|full|both] [--json]
"""

import argparse
import json
import math
import sys
import time

try:
    import torch
    from torch import nn
except ImportError:
    print(
        "train_pytorch.py: PyTorch is not installed here (pip install torch); "
        "the side-by-side figure needs it",
        file=sys.stderr,
    )
    sys.exit(2)

STATE_DIM = 40
TASKS = 3
TASK_EMBEDDING_DIM = 16
HIDDEN = (256, 256)
HORIZON = 8
ARMS = 2
PROTOTYPES = 16
LATENT_DIM = 3
FRAME_HIDDEN = 64
REST_DIMS = 1
ACTION_DIMS = 6 + REST_DIMS


def linear(fan_in, fan_out):
    """A linear layer initialised as mcf_proto::init does: weights uniform
    +-1/sqrt(fan_in), biases zero."""
    layer = nn.Linear(fan_in, fan_out)
    bound = 1.0 / math.sqrt(fan_in)
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.zeros_(layer.bias)
    return layer


class Prototypes(nn.Module):
    def __init__(self, feature_dim):
        super().__init__()
        steps = HORIZON * ARMS
        self.gates = linear(feature_dim, steps * PROTOTYPES)
        self.scales = linear(feature_dim, steps * LATENT_DIM)
        self.dictionary = nn.Parameter(torch.randn(PROTOTYPES, 3, LATENT_DIM) * math.sqrt(1.0 / 3.0))

    def forward(self, h):
        batch = h.shape[0]
        logits = self.gates(h).reshape(batch * HORIZON * ARMS, PROTOTYPES)
        gates = torch.softmax(logits, dim=-1)
        mixed = (gates @ self.dictionary.reshape(PROTOTYPES, 3 * LATENT_DIM)).reshape(
            batch, HORIZON, ARMS, 3, LATENT_DIM
        )
        z = self.scales(h).reshape(batch, HORIZON, ARMS, 1, LATENT_DIM)
        return (mixed * z).sum(-1)


def rotation_from_6d(x):
    a1, a2 = x[..., 0:3], x[..., 3:6]

    def normalise(v):
        return v / torch.sqrt((v * v).sum(-1, keepdim=True) + 1e-12)

    b1 = normalise(a1)
    b2 = normalise(a2 - b1 * (b1 * a2).sum(-1, keepdim=True))
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


class Policy(nn.Module):
    def __init__(self, head):
        super().__init__()
        self.head = head
        self.task_embedding = nn.Embedding(TASKS, TASK_EMBEDDING_DIM)
        layers, width = [], STATE_DIM + TASK_EMBEDDING_DIM
        for out in HIDDEN:
            layers.append(linear(width, out))
            width = out
        self.layers = nn.ModuleList(layers)
        if head == "mlp":
            self.direct = linear(width, HORIZON * ARMS * ACTION_DIMS)
        else:
            self.frame_hidden = linear(width, FRAME_HIDDEN)
            self.frame_out = linear(FRAME_HIDDEN, ARMS * 6)
            self.register_buffer("identity_6d", torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0] * ARMS))
            self.translation = Prototypes(width)
            self.rotation = Prototypes(width)
            self.rest = linear(width, HORIZON * ARMS * REST_DIMS)

    def forward(self, state, task):
        x = torch.cat([state, self.task_embedding(task)], dim=-1)
        for layer in self.layers:
            x = torch.relu(layer(x))
        batch = x.shape[0]
        if self.head == "mlp":
            return self.direct(x).reshape(batch, HORIZON, ARMS, ACTION_DIMS), None
        six = self.frame_out(torch.relu(self.frame_hidden(x))) + self.identity_6d
        frames = rotation_from_6d(six.reshape(batch, ARMS, 6))
        r = frames.unsqueeze(1)
        dx = (r * self.translation(x).unsqueeze(3)).sum(-1)
        dr = (r * self.rotation(x).unsqueeze(3)).sum(-1)
        rest = self.rest(x).reshape(batch, HORIZON, ARMS, REST_DIMS)
        return torch.cat([dx, dr, rest], dim=-1), frames


def smooth_l1(abs_error, beta=1.0):
    m = abs_error.clamp(0.0, beta)
    return m * m * (0.5 / beta) + (abs_error - m)


def ortho(dictionary):
    gram = dictionary.transpose(1, 2) @ dictionary
    eye = torch.eye(LATENT_DIM)
    return ((gram - eye) ** 2).sum()


def loss(policy, state, task, target):
    pred, frames = policy(state, task)
    abs_error = (pred - target).abs()
    per_arm = abs_error[..., 0:3].sum(-1) + smooth_l1(abs_error[..., 3:6]).sum(-1) + abs_error[..., 6:].sum(-1)
    total = per_arm.mean()
    if frames is not None:
        total = total + 0.01 * (ortho(policy.translation.dictionary) + ortho(policy.rotation.dictionary))
        half = frames.shape[0] // 2
        cos = ((frames[half:] * frames[:half]).sum(-1).sum(-1) - 1.0) * 0.5
        total = total + 0.1 * (1.0 - cos).mean()
    return total


def steps_per_s(head, batch_size, steps):
    torch.manual_seed(0)
    policy = Policy(head)
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-4)
    generator = torch.Generator().manual_seed(0)
    batches = [
        (
            torch.rand(batch_size, STATE_DIM, generator=generator) * 2 - 1,
            torch.randint(0, TASKS, (batch_size,), generator=generator),
            torch.rand(batch_size, HORIZON, ARMS, ACTION_DIMS, generator=generator) * 2 - 1,
        )
        for _ in range(8)
    ]

    def step(i):
        state, task, target = batches[i % len(batches)]
        opt.zero_grad()
        total = loss(policy, state, task, target)
        total.backward()
        opt.step()

    for i in range(10):
        step(i)
    began = time.perf_counter()
    for i in range(max(steps, 1)):
        step(i)
    return max(steps, 1) / (time.perf_counter() - began)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100, help="timed steps per head (default 100)")
    parser.add_argument("--batch-size", type=int, default=256, help="samples per step (default 256)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--head", choices=["mlp", "full", "both"], default="both")
    parser.add_argument("--json", action="store_true", help="one JSON object per head")
    args = parser.parse_args()
    if args.batch_size < 2 or args.batch_size % 2:
        parser.error("--batch-size must be even (the batch holds consecutive pairs)")
    torch.set_num_threads(max(args.threads, 1))
    heads = ["mlp", "full"] if args.head == "both" else [args.head]
    for head in heads:
        rate = steps_per_s(head, args.batch_size, args.steps)
        if args.json:
            print(
                json.dumps(
                    {
                        "head": head,
                        "batch_size": args.batch_size,
                        "steps_per_s": rate,
                        "threads": torch.get_num_threads(),
                        "torch": torch.__version__,
                    }
                )
            )
        else:
            print(f"{head:<8} batch {args.batch_size}: {rate:.1f} steps/s (torch {torch.__version__})")


if __name__ == "__main__":
    main()
