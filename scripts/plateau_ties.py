"""Which rewards tie at the step cap in PoWER's memory: the plateau hypothesis, measured.

    python scripts/plateau_ties.py TEACHING_DIR [--scenario S] [--runs N] [--episodes E]

Trains PoWER (the study's settings, the Python search: the same memory rule the compiled
mirror follows) under the baseline reward and under the dir's learned rewards (SOAP, REIRL,
REIRLp) from scratch, and counts at every tell with a full memory: rollouts admitted because
strictly better, exact ties, worse than the worst kept (all on the return alone); and, for
rollouts that ran to the step cap while every kept entry also had, how many were worse on the
return and how many the search admitted (the mean then moves) or rejected (it freezes): on
engine 4 the cap rule admits a capped rollout whatever its return once a failure was seen.
Hypothesis (issue 18): only the baseline's integer returns tie at the cap, so
only its mean keeps drifting among capped rollouts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.rl.search import make_search
from soaprl.rl.training import TrainConfig, initial_theta, make_rollout


def count_ties(config: TrainConfig, run: int) -> dict[str, Any]:
    """One run of ``config`` with every tell classified against PoWER's memory (see module doc)."""
    rollout = make_rollout(config)
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(run,)))
    search = make_search(config.method, initial_theta(config, rollout.n_params), config.search_options)
    cap = int(config.max_steps or 5000)
    c = {"better": 0, "tie": 0, "rejected": 0, "capped_all_capped": 0, "capped_admitted": 0,
         "capped_rejected": 0, "capped_worse_on_return": 0, "capped_rollouts": 0}
    capped_memory: dict[int, bool] = {}
    deficits: list[float] = []
    lo, hi = np.inf, -np.inf
    for episode in range(config.episodes):
        theta = search.mean.copy() if config.start_rolled_out and episode == 0 else search.ask(rng)
        out = rollout.run(theta)
        power = search.search
        memory = power._memory
        full = len(memory) >= power.config.n_best
        capped = out.steps >= cap
        c["capped_rollouts"] += int(capped)
        lo, hi = min(lo, out.ret), max(hi, out.ret)
        all_capped = False
        if full:
            worst = memory[0][0]
            kind = "better" if out.ret > worst else "tie" if out.ret == worst else "rejected"
            c[kind] += 1  # on the return alone
            all_capped = all(capped_memory.get(m[1], False) for m in memory)
        entry = power._count
        capped_memory[entry] = capped
        search.tell(theta, out.ret, out.terminated)
        if full and capped and all_capped:
            # What the search did (engine 4's cap rule admits a capped rollout whatever its
            # return once a failure was seen), and what the return alone would have done.
            admitted = any(m[1] == entry for m in power._memory)
            c["capped_all_capped"] += 1
            c["capped_admitted" if admitted else "capped_rejected"] += 1
            c["capped_worse_on_return"] += int(kind == "rejected")
            if kind == "rejected" and hi > lo:
                # How far below the worst kept, relative to the run's return range so far.
                deficits.append(float((worst - out.ret) / (hi - lo)))
    return {**c, "deficits": deficits}


def main(argv: list[str] | None = None) -> int:
    """Print the counts per reward."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--scenario", default="cart-position")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args(argv)
    rewards: dict[str, Any] = {"baseline": None}
    try:
        for name in ("soap", "reirl", "reirlp"):
            path = args.dir / f"reward-{name}.json"
            if path.is_file():
                rewards[name] = LinearReward.load(path).to_dict()
    except SoaprlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"scenario {args.scenario}, {args.runs} runs x {args.episodes} episodes, PoWER from scratch; "
          "counts over tells with a full memory")
    print("| reward | strictly better | exact tie | worse | capped rollouts | capped, memory all capped: "
          "worse on return | ... admitted / rejected by the search | worse capped: deficit / return range, "
          "median (90th pct) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, reward in rewards.items():
        cfg = TrainConfig(task="cartpole", scenario=args.scenario, reward=reward, reward_name=name,
                          method="power", episodes=args.episodes, eval_every=args.episodes, seed=0)
        total: dict[str, Any] = {}
        for run in range(args.runs):
            for k, v in count_ties(cfg, run).items():
                total[k] = total.get(k, 0 if k != "deficits" else []) + v
        print(f"| {name} | {total['better']} | {total['tie']} | {total['rejected']} | "
              f"{total['capped_rollouts']} | "
              f"{total['capped_worse_on_return']} of {total['capped_all_capped']} | "
              f"{total['capped_admitted']} / {total['capped_rejected']} | "
              + (f"{np.median(d):.2g} ({np.percentile(d, 90):.2g})" if (d := total["deficits"]) else "-")
              + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
