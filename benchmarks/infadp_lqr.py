"""INFADP against the LQR optimum on the double integrator (no observation noise).

The task is linear-quadratic and the model exact, so a correct INFADP with an MLP actor must
approach the discounted LQR controller (gain from the DARE with gamma 0.99; paper appendix E).
Trains INFADP, then evaluates it and the LQR policy ``a = clip(-K x)`` from the same start states
(seeds ``--eval-seed`` ..) and prints both mean returns and their ratio. One torch thread.

    python benchmarks/infadp_lqr.py --steps 40000 --prediction-steps 10 --actor-lr 3e-4
    python benchmarks/infadp_lqr.py --steps 2800000 --prediction-steps 1 --actor-lr 3e-5 \
        --critic-lr 8e-5 --eval-every 200000       # table 9 at the original's budget
    python benchmarks/infadp_lqr.py --steps 60000 --prediction-steps 10 --actor-lr 1e-4 \
        --critic-lr 3e-4 --batch-size 256 --gradient-steps 4 --lr-schedule linear \
        --critic-hidden 256 256 --train-episode-steps 50 --eval-every 5000 \
        --select-episodes 20       # within 5 % of LQR on every seed (docs/model_based.md)

The defaults here are not table 9's learning rates (3e-5 / 8e-5 need hundreds of thousands of
updates: the original example ran 350k iterations, 111 min here beside other jobs); every evaluation
prints the actor's offset ``u(0)`` and finite-difference gain beside the ratio;
``docs/model_based.md`` records the runs.

Two oracle modes separate INFADP's two halves (``--updates`` network updates, one env
iteration of 8 steps every ``--collect-every`` updates to keep the buffer on-policy):

* ``--oracle value``: the target value is the exact discounted LQR value ``V*(x) = -x'Px``
  (frozen); only the policy step runs. If the policy loss and the gradient through the model
  are right, the MLP policy reaches the LQR cost.
* ``--oracle policy``: the policy is the LQR feedback (frozen); only the value step runs, on
  LQR trajectories. Prints the error of the learned ``dV/dx2`` against ``-2 (P x)_2`` on a grid
  over the evaluation square and the action error it implies in the policy step,
  ``gamma * B' dV_err / (2 (R + gamma B'PB))``: what the learned value costs the policy.
* ``--oracle fit``: as ``policy``, but V is regressed on the exact value ``V*(x)`` of the
  stored states instead of INFADP's TD target: the accuracy the [64, 64] ReLU network reaches
  on these data at all, the floor the value step's error is to be read against.
* ``--oracle fitted``: ``fit``, then ``value`` against that fitted V (frozen) instead of the
  exact one: how close to the LQR cost the policy step gets with a value as accurate as this
  network can be.

    python benchmarks/infadp_lqr.py --oracle value --prediction-steps 1 --updates 8000 \
        --actor-lr 3e-4
    python benchmarks/infadp_lqr.py --oracle policy --prediction-steps 1 --updates 15000 \
        --batch-size 256 --critic-lr 1e-3
    python benchmarks/infadp_lqr.py --oracle fit --updates 15000 --batch-size 256 \
        --critic-lr 1e-3

``--summary docs/results/infadp_lqr_linear60k_s*.json`` prints the table of such runs (the
ratio at each evaluation, the first step within 5 %, the step from which it stays within, and
per setting the IQM of the final ratios with its interval, labelled: the 95 % bootstrap CI
from 5 runs on, the range below) without training;
``--plot PNG`` draws them.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.algorithms.envs import make_env
from agents.algorithms.infadp import INFADP, INFADPConfig
from agents.algorithms.lqr import lqr_gain, lqr_matrices, lqr_value_matrix
from agents.runs.evaluate import evaluate_policy

ENV = "SmoothGym/DoubleIntegrator-v0"


class QuadraticValue(torch.nn.Module):
    """``V(x) = -x'Px``: the exact LQR value, as a frozen module."""

    def __init__(self, p: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("p", torch.as_tensor(p, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return -((x @ self.p) * x).sum(-1, keepdim=True)


class LinearFeedback(torch.nn.Module):
    """``a = clip(-K x, -5, 5)`` in the agents' normalised units (divided by the bound 5)."""

    def __init__(self, gain: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("k", torch.as_tensor(gain, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp(-(x @ self.k.T), -5.0, 5.0) / 5.0


def policy_summary(agent: INFADP) -> str:
    """The actor's force at the origin and its finite-difference gain ``-(pi(e_i) - pi(0))``:
    an offset ``u(0)`` moves the closed loop's rest point off the origin, a gain error shapes
    the transient."""
    with torch.no_grad():
        u0 = agent.actor(torch.zeros(1, 2)) * 5.0
        k_fit = -(agent.actor(torch.eye(2)) * 5.0 - u0)[:, 0].numpy()
    return (f"u(0) {float(u0[0, 0]):+.4f}  finite-difference gain "
            f"[{k_fit[0]:.3f}, {k_fit[1]:.3f}]")


def run_oracle(mode: str, agent: INFADP, args: argparse.Namespace, evaluate: Any,
               value: torch.nn.Module | None = None) -> None:
    """Train one half of INFADP against the exact other half (module docstring); ``value``
    replaces the exact value in ``value`` mode."""
    p, gain, gamma = lqr_value_matrix(), lqr_gain(), agent.config.gamma
    _, B_MAT, _, R_MAT = lqr_matrices()
    exact = QuadraticValue(p)
    if mode == "fitted":
        actor = agent.actor
        run_oracle("fit", agent, args, evaluate)
        agent.actor = actor
        print("policy steps against the fitted V, frozen:", flush=True)
        run_oracle("value", agent, args, evaluate,
                   value=copy.deepcopy(agent.value).requires_grad_(False))
        return
    if mode == "value":
        agent.value_target = exact if value is None else value
    else:
        agent.actor = LinearFeedback(gain)
    agent.collect(agent.config.learning_starts)
    w = args.eval_half_width
    axis = np.linspace(-w, w, 11)
    grid = torch.tensor([[x1, x2] for x1 in axis for x2 in axis], dtype=torch.float32)
    true_grad = -2.0 * grid.double().numpy() @ p
    scale = gamma / (2.0 * float(R_MAT[0, 0] + gamma * (B_MAT.T @ p @ B_MAT)[0, 0]))
    t0 = time.perf_counter()
    for i in range(1, args.updates + 1):
        obs, state = agent.buffer.sample(agent.config.batch_size, agent.gen)
        if mode == "value":
            agent.actor_step(agent.policy_loss(obs, state))
        elif mode == "fit":
            agent.critic_step(((agent.value(obs) - exact(state)) ** 2).mean())
        else:
            agent.critic_step(agent.value_loss(obs, state)[0])
        if i % args.collect_every == 0:
            agent.collect(agent.config.train_freq)
        if i % args.report_every and i != args.updates:
            continue
        if mode == "value":
            print(f"update {i:6d}  {time.perf_counter() - t0:6.1f} s  ratio to LQR cost "
                  f"{evaluate(agent.predict):.4f}  {policy_summary(agent)}", flush=True)
        else:
            g = grid.clone().requires_grad_(True)
            (grad,) = torch.autograd.grad(agent.value(g).sum(), g)
            err = grad.double().numpy() - true_grad
            du = scale * np.abs(err @ B_MAT[:, 0])
            print(f"update {i:6d}  {time.perf_counter() - t0:6.1f} s  |dV/dx2 error| mean "
                  f"{np.abs(err[:, 1]).mean():.2f} max {np.abs(err[:, 1]).max():.2f} (true "
                  f"|dV/dx2| up to {np.abs(true_grad[:, 1]).max():.1f})  implied |action "
                  f"error| mean {du.mean():.3f} max {du.max():.3f} N", flush=True)


def train_with_evaluations(agent: INFADP, steps: int, every: int,
                           evaluate: Callable[[INFADP], dict[str, Any]]) -> list[dict[str, Any]]:
    """Train ``agent`` to ``steps``, pausing every ``every`` steps for ``evaluate(agent)``.

    One horizon, ``steps``, for every ``learn`` call: the linear schedule's progress is
    ``global_step`` over learn()'s ``total_steps``, so ``learn(next evaluation step)`` would
    decay the rates to their final value before every evaluation. The callback pauses instead.
    Returns the evaluations' records.
    """
    history: list[dict[str, Any]] = []
    pause_at = 0

    def until_pause(agent: INFADP, finished: Any) -> bool:
        return agent.global_step < pause_at

    while agent.global_step < steps:
        pause_at = min(steps, agent.global_step + every)
        agent.learn(steps, until_pause)
        history.append(evaluate(agent))
    return history


def summarize_runs(paths: list[str], bar: float = 1.05) -> str:
    """A Markdown table of ``--json`` outputs: one row per run, then one per setting.

    Per run: the ratio at each evaluation, the first step within ``bar``, the step from which
    every evaluation is within it ("within from": ``never`` if the last one is not), whether
    it held from the first ("held"), the final ratio, and the one the held-out starts selected
    (``--select-episodes``). Per setting (the runs whose config, steps and training episodes
    agree): how many ended within the bar and held it, the IQM of the final ratios with its
    interval as :func:`agents.analysis.stats.summarize` gives it and names it (the 95 %
    bootstrap CI from 5 runs on, the range below), and how many selected ratios are within.
    """
    from agents.analysis.stats import summarize

    settings: dict[int, list[dict[str, Any]]] = {}
    rows = ["| run | seed | steps | ratio at each evaluation | first within | within from "
            "| held | final | selected (step: ratio) |", "|---|---|---|---|---|---|---|---|---|"]
    for path, run, setting in read_runs(paths):
        steps = [h["step"] for h in run["history"]]
        ratios = [h["ratio"] for h in run["history"]]
        inside = [r <= bar for r in ratios]
        first = inside.index(True) if any(inside) else None
        outside = [i for i, ok in enumerate(inside) if not ok]
        settled = None if not inside[-1] else (outside[-1] + 1 if outside else 0)
        run["held"] = first is not None and first == settled
        settings.setdefault(setting, []).append(run)
        rows.append(f"| {Path(path).name} | {run['seed']} | {run['steps']} | "
                    f"{', '.join(f'{r:.4g}' for r in ratios)} | "
                    f"{'never' if first is None else steps[first]} | "
                    f"{'never' if settled is None else steps[settled]} | "
                    f"{'yes' if run['held'] else 'no'} | {ratios[-1]:.4f} | "
                    f"{_selected(run)} |")
    rows += ["", "| setting | runs | final within | held | IQM of the final ratio [interval] "
             "| selected within |", "|---|---|---|---|---|---|"]
    for i, runs in settings.items():
        finals = [r["history"][-1]["ratio"] for r in runs]
        s = summarize(finals)
        chosen = [r["select"]["ratio"] for r in runs if r.get("select")]
        selected = f"{sum(c <= bar for c in chosen)} of {len(chosen)}" if chosen else "-"
        rows.append(f"| {_setting_label(i, runs[0])} | {len(runs)} | "
                    f"{sum(f <= bar for f in finals)} | {sum(r['held'] for r in runs)} | "
                    f"{s.iqm:.4f} [{s.ci_low:.4f}, {s.ci_high:.4f}] ({s.interval}) | {selected} |")
    return "\n".join(rows)


def read_runs(paths: list[str]) -> list[tuple[str, dict[str, Any], int]]:
    """``(path, run, setting)`` of each ``--json`` output; settings are numbered from 1 in the
    order first seen (the runs that agree in everything but the seed, :func:`_setting`)."""
    keys: list[str] = []
    out = []
    for path in paths:
        with open(path) as f:
            run = json.load(f)
        key = _setting(run)
        if key not in keys:
            keys.append(key)
        out.append((path, run, keys.index(key) + 1))
    return out


def _setting(run: dict[str, Any]) -> str:
    """What makes runs one setting: everything they record but the seed and the results.

    Outputs without ``lr_horizon`` predate the schedule fix: a linear schedule there restarted
    at every evaluation (docs/model_based.md, the rows marked with a dagger).
    """
    return json.dumps([run["config"], run["steps"], run.get("train_episode_steps"),
                       run.get("lr_horizon")], sort_keys=True)


def _setting_label(i: int, run: dict[str, Any]) -> str:
    label = f"{i} ({run['steps']} steps, episodes {run.get('train_episode_steps') or 200}"
    if run["config"].get("lr_schedule") == "linear":
        label += ", linear decay" if run.get("lr_horizon") else ", saw-tooth decay"
    return label + ")"


def _selected(run: dict[str, Any]) -> str:
    """``step: ratio`` of the evaluation the held-out starts selected (``-`` without them)."""
    chosen = run.get("select")
    return "-" if not chosen else f"{chosen['step']}: {chosen['ratio']:.4f}"


def plot_runs(paths: list[str], figure: str, bar: float = 1.05) -> None:
    """The ratio at each evaluation of these ``--json`` outputs, one line per run (log scale),
    one line style per setting (numbered as :func:`summarize_runs` numbers them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.analysis.colors import LINESTYLES, MARKERS, color_of, shades

    runs = read_runs(paths)
    seeds = sorted({run["seed"] for _, run, _ in runs})
    colors = dict(zip(seeds, shades(color_of("mlp"), len(seeds)), strict=True))  # MLP's seeds
    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    for _, run, i in runs:
        steps = [h["step"] for h in run["history"]]
        ax.plot(steps, [h["ratio"] - 1 for h in run["history"]], ms=3,
                marker=MARKERS[seeds.index(run["seed"]) % len(MARKERS)],
                ls=LINESTYLES[(i - 1) % len(LINESTYLES)], color=colors[run["seed"]],
                label=f"setting {i}, seed {run['seed']}")
    ax.axhline(bar - 1, color="k", lw=0.8, label=f"the bar: {100 * (bar - 1):.0f} % above LQR")
    low = min(min(line.get_ydata()) for line in ax.get_lines())
    if low > 0:
        ax.set_yscale("log")
    else:  # a run may end a hair below LQR's finite-episode return
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(bottom=1.5 * low)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("INFADP cost / LQR cost - 1")
    ax.set_title("INFADP (MLP) vs LQR, SmoothGym/DoubleIntegrator-v0, 20 starts")
    ax.legend(fontsize=7, ncol=2)
    Path(figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=120, bbox_inches="tight")
    print(f"figure: {figure}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--prediction-steps", type=int, default=10)
    ap.add_argument("--actor-lr", type=float, default=3e-4)
    ap.add_argument("--critic-lr", type=float, default=1e-3)
    ap.add_argument("--tau", type=float, default=0.2)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--critic-hidden", type=int, nargs="+", default=[64, 64], metavar="N",
                    help="V's ReLU hidden layers, as agents.train's flag (table 9: 64 64)")
    ap.add_argument("--gradient-steps", type=int, default=1)
    ap.add_argument("--lr-schedule", choices=("constant", "linear"), default="constant",
                    help="learning rates constant or decayed linearly over --steps")
    ap.add_argument("--exploration-noise", type=float, default=0.0,
                    help="Gaussian std in force units (table 9: 0)")
    ap.add_argument("--train-episode-steps", type=int, default=None,
                    help="truncate training episodes here (default: the env's 200): more "
                         "starts, fewer steps at the rest point")
    ap.add_argument("--eval-every", type=int, default=5000)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=10_000)
    ap.add_argument("--eval-half-width", type=float, default=0.5,
                    help="evaluation starts U[-w, w]^2 (0.5: the paper's work space)")
    ap.add_argument("--select-episodes", type=int, default=0,
                    help="also score every evaluation on this many held-out starts (seeds "
                         "--select-seed ..) and report the evaluation they select (the best "
                         "held-out return) on the test starts: model selection that never "
                         "sees the starts it is scored on")
    ap.add_argument("--select-seed", type=int, default=20_000,
                    help="first seed of the held-out starts (the test starts: --eval-seed ..)")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--oracle", choices=("value", "policy", "fit", "fitted"),
                    help="train one half against the exact other half (module docstring)")
    ap.add_argument("--updates", type=int, default=12_000, help="updates in --oracle mode")
    ap.add_argument("--collect-every", type=int, default=8,
                    help="updates per 8-step env iteration in --oracle mode")
    ap.add_argument("--report-every", type=int, default=2000)
    ap.add_argument("--summary", nargs="+", metavar="JSON",
                    help="print the table of these --json outputs and exit (no training)")
    ap.add_argument("--plot", metavar="PNG",
                    help="with --summary: also draw their ratios over the steps here")
    args = ap.parse_args()
    if args.select_episodes and not (
            args.select_seed >= args.eval_seed + args.episodes
            or args.eval_seed >= args.select_seed + args.select_episodes):
        ap.error(f"--select-seed {args.select_seed}: the held-out starts overlap the test "
                 f"starts (--eval-seed {args.eval_seed}, {args.episodes} episodes)")
    if args.plot and not args.summary:
        ap.error("--plot draws the runs of --summary; give --summary JSON ...")
    if args.summary:
        print(summarize_runs(args.summary))
        if args.plot:
            plot_runs(args.summary, args.plot)
        return
    torch.set_num_threads(1)

    w = args.eval_half_width
    kw = {"init_low": -w, "init_high": w}
    gain = lqr_gain()

    def lqr(obs: np.ndarray) -> np.ndarray:
        return -(gain @ np.asarray(obs, dtype=np.float64))

    lqr_res = evaluate_policy(lqr, ENV, episodes=args.episodes, seed=args.eval_seed,
                              make_kwargs=kw)
    cfg = INFADPConfig(prediction_steps=args.prediction_steps, actor_lr=args.actor_lr,
                       critic_lr=args.critic_lr, tau=args.tau, batch_size=args.batch_size,
                       gradient_steps=args.gradient_steps,
                       critic_hidden_sizes=tuple(args.critic_hidden),
                       exploration_noise=args.exploration_noise,
                       lr_schedule=args.lr_schedule)
    train_kwargs = ({} if args.train_episode_steps is None
                    else {"max_episode_steps": args.train_episode_steps})
    agent = INFADP(make_env(ENV, make_kwargs=train_kwargs), "mlp", config=cfg, seed=args.seed)
    print(f"LQR K = {gain.ravel().round(4).tolist()}; LQR return {lqr_res.return_mean:.4f} "
          f"(+- {lqr_res.return_std:.4f}) over {args.episodes} starts U[-{w}, {w}]^2")
    print(f"INFADP config: {json.dumps(cfg.to_dict())}")
    if args.oracle:
        def ratio(policy: Any) -> float:
            res = evaluate_policy(policy, ENV, episodes=args.episodes, seed=args.eval_seed,
                                  make_kwargs=kw)
            return res.return_mean / lqr_res.return_mean

        run_oracle(args.oracle, agent, args, ratio)
        return
    held_out = None
    if args.select_episodes:
        held_out = evaluate_policy(lqr, ENV, episodes=args.select_episodes,
                                   seed=args.select_seed, make_kwargs=kw).return_mean

    def evaluation(agent: INFADP) -> dict[str, Any]:
        res = evaluate_policy(agent.predict, ENV, episodes=args.episodes, seed=args.eval_seed,
                              make_kwargs=kw)
        record = {"step": agent.global_step, "return": res.return_mean,
                  "ratio": res.return_mean / lqr_res.return_mean}
        shown = ""
        if held_out is not None:  # the model-selection score, on starts the test never sees
            sel = evaluate_policy(agent.predict, ENV, episodes=args.select_episodes,
                                  seed=args.select_seed, make_kwargs=kw).return_mean
            record.update(select_return=sel, select_ratio=sel / held_out)
            shown = f"  held-out ratio {sel / held_out:.4f}"
        print(f"step {agent.global_step:7d}  {time.perf_counter() - t0:7.1f} s  INFADP return "
              f"{res.return_mean:.4f}  LQR {lqr_res.return_mean:.4f}  ratio "
              f"{record['ratio']:.4f}{shown}  {policy_summary(agent)}", flush=True)
        return record

    t0 = time.perf_counter()
    history = train_with_evaluations(agent, args.steps, args.eval_every, evaluation)
    final = history[-1]
    verdict = "within" if final["ratio"] <= 1.05 else "NOT within"
    print(f"final: INFADP {final['return']:.4f} vs LQR {lqr_res.return_mean:.4f}: "
          f"{100 * (final['ratio'] - 1):.2f} % above the LQR cost ({verdict} 5 %)")
    selected = None
    if held_out is not None:
        selected = max(history, key=lambda h: h["select_return"])
        verdict = "within" if selected["ratio"] <= 1.05 else "NOT within"
        print(f"selected (the best held-out return, step {selected['step']}): INFADP "
              f"{selected['return']:.4f}: {100 * (selected['ratio'] - 1):.2f} % above the LQR "
              f"cost on the test starts ({verdict} 5 %)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"lqr_return": lqr_res.return_mean, "infadp_return": final["return"],
                       "ratio": final["ratio"], "history": history, "config": cfg.to_dict(),
                       "seed": args.seed, "steps": args.steps,
                       "train_episode_steps": args.train_episode_steps,
                       "lr_horizon": args.steps,  # the schedule decays over the whole run
                       "select": None if selected is None else {
                           "episodes": args.select_episodes, "seed": args.select_seed,
                           "lqr_return": held_out, "step": selected["step"],
                           "ratio": selected["ratio"]}}, f, indent=1)


if __name__ == "__main__":
    main()
