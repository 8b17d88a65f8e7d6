"""Speed of lipsnet.LipsNet against a plain MLP and a reference (official-style) MGN.

Run:  python benchmarks/lipsnet_speed.py [--repeats 15] [--quick]

Paper sizes: f hidden [64, 64], K hidden [32]; input/output 2/1, 15/1, 24/6, 376/17; batch 1,
100, 256. One thread (torch.set_num_threads(1)) for stability; every number is the median over
``--repeats`` timing rounds of the per-call time, all measured in this one run.

Baselines, written here:
* MLP: nn.Sequential of the same f sizes (what one would use without LipsNet);
* RefMGN: LipsNet-L the official way - J_f with torch.func jacrev inside vmap on every call
  (inference included), Frobenius norm, and the lambda*K^2 gradient applied by a backward()
  inside forward() in train mode.

Printed ratios: "infer x MLP" = LipsNet-L inference time / MLP inference time (target <= 3 at
batch 1); "train speed-up" = RefMGN training step time / LipsNet-L training step time (forward
+ backward; target >= 3 for inputs up to 24 and >= 1.5 at 376/17, batch 100).

LipsNet-L in the first table is the default network: pure PyTorch, training through autograd.
A second table compares it in the same run with the opt-in C++ training node
(``LipsNet(..., fused_backward=True)``, ``lipsnet.cpp``; built before timing, which needs a C++
toolchain): "autograd / node" = default training step time / node training step time.
``--no-node`` skips that table (and the build).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import torch
from torch import Tensor, nn

from lipsnet import LipsNet, cpp, training_path

SIZES = [(2, 1), (15, 1), (24, 6), (376, 17)]
BATCHES = [1, 100, 256]


def mlp(sizes: list[int], act: type[nn.Module] = nn.ReLU, last: nn.Module | None = None):
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(act())
    if last is not None:
        layers.append(last)
    return nn.Sequential(*layers)


class RefMGN(nn.Module):
    """LipsNet-L as the official module computes it (jacrev + vmap on every forward)."""

    def __init__(self, n_in: int, n_out: int, penalty: float = 1e-3, eps: float = 1e-4) -> None:
        super().__init__()
        self.f = mlp([n_in, 64, 64, n_out])
        self.k = mlp([n_in, 32, 1], act=nn.Tanh, last=nn.Softplus())
        self.penalty, self.eps = penalty, eps

    def forward(self, x: Tensor) -> Tensor:
        jac = torch.func.vmap(torch.func.jacrev(self.f))(x)
        norm = torch.linalg.matrix_norm(jac, ord="fro").unsqueeze(-1)
        k = self.k(x)
        if self.training and torch.is_grad_enabled():
            (self.penalty * k.square().mean()).backward(retain_graph=True)
        return k * self.f(x) / (norm + self.eps)


def _calibrate(fn: Callable[[], object], min_time: float) -> int:
    """Number of calls that takes at least ``min_time`` seconds (after a warm-up)."""
    for _ in range(3):
        fn()
    n = 1
    while True:
        t0 = time.process_time()
        for _ in range(n):
            fn()
        if time.process_time() - t0 >= min_time or n >= 1 << 16:
            return n
        n *= 2


def per_call(fns: dict[str, Callable[[], object]], repeats: int, min_time: float = 0.01):
    """Median over ``repeats`` rounds of the mean time of one call, per function (seconds).

    The functions are interleaved round by round, so a burst of load from other processes
    hits all of them alike and the ratios stay fair.
    """
    counts = {name: _calibrate(fn, min_time) for name, fn in fns.items()}
    rounds: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            n = counts[name]
            t0 = time.process_time()
            for _ in range(n):
                fn()
            rounds[name].append((time.process_time() - t0) / n)
    return {name: statistics.median(r) for name, r in rounds.items()}


def infer_fn(net: nn.Module, x: Tensor) -> Callable[[], object]:
    net.eval()

    def run() -> object:
        with torch.no_grad():
            return net(x)

    return run


def train_fn(net: nn.Module, x: Tensor) -> Callable[[], object]:
    net.train()

    def run() -> object:
        # Forward + backward only (zero_grad and optimizer steps cost the same for every
        # model and are left out); gradients simply accumulate between calls.
        out = net(x)
        out.square().mean().backward()
        return out

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, batch 1 and 100")
    parser.add_argument("--no-node", action="store_true", help="skip the C++ node's table")
    args = parser.parse_args()
    repeats = 5 if args.quick else args.repeats
    batches = [1, 100] if args.quick else BATCHES
    torch.set_num_threads(1)
    torch.manual_seed(0)
    if not args.no_node:
        cpp.load()  # build (or load) the C++ node before any timing
    print(f"torch {torch.__version__}, 1 thread, median of {repeats} rounds; times in microseconds")
    header = (
        "| in/out | batch | MLP infer | LipsNet-L infer | Ref infer | infer x MLP | "
        "MLP train | LipsNet-L train | Ref train | train speed-up |"
    )
    print(header)
    print("|" + "---|" * 10)
    for n_in, n_out in SIZES:
        plain = mlp([n_in, 64, 64, n_out])
        ours = LipsNet(n_in, n_out, local=True, fused_backward=False)
        ref = RefMGN(n_in, n_out)
        for batch in batches:
            x = torch.randn(batch, n_in)
            nets = {"mlp": plain, "ours": ours, "ref": ref}
            t = {}
            for mode, make in (("infer", infer_fn), ("train", train_fn)):
                times = per_call({name: make(net, x) for name, net in nets.items()}, repeats)
                t.update({(name, mode): v for name, v in times.items()})
            us = {k: v * 1e6 for k, v in t.items()}
            print(
                f"| {n_in}/{n_out} | {batch} | {us['mlp', 'infer']:.1f} | {us['ours', 'infer']:.1f}"
                f" | {us['ref', 'infer']:.1f} | {t['ours', 'infer'] / t['mlp', 'infer']:.2f} | "
                f"{us['mlp', 'train']:.1f} | {us['ours', 'train']:.1f} | {us['ref', 'train']:.1f}"
                f" | {t['ref', 'train'] / t['ours', 'train']:.2f} |",
                flush=True,
            )
    if args.no_node:
        return
    print()
    node = "built" if cpp.available() else f"unavailable: {cpp.unavailable_reason()}"
    print(f"LipsNet-L training step: default (autograd) vs the opt-in C++ node ({node})")
    print("| in/out | batch | node path taken | autograd train | node train | autograd / node |")
    print("|" + "---|" * 6)
    for n_in, n_out in SIZES:
        ours = LipsNet(n_in, n_out, local=True, fused_backward=False)
        node_net = copy.deepcopy(ours)
        node_net.fused_backward = True
        assert training_path(ours) == "autograd"
        for batch in batches:
            x = torch.randn(batch, n_in)
            node_net.train()
            path = "C++ node" if "LipsNetMGN" in node_net(x).grad_fn.name() else "autograd"
            t = per_call({"a": train_fn(ours, x), "n": train_fn(node_net, x)}, repeats)
            print(
                f"| {n_in}/{n_out} | {batch} | {path} | {t['a'] * 1e6:.1f} | {t['n'] * 1e6:.1f} "
                f"| {t['a'] / t['n']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
