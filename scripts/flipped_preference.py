"""Measure what one mistaken last preference does to each learner (docs/objectives.md, "Defaults").

For each teacher seed, the ``noisy`` teacher teaches the cart-pole (first run's start); the
session's last preference is flipped (the final, full-length episode judged worse than the
early failure before it), every learner variant learns a reward from it, and PoWER trains
from the taught policy (rolled out first) under that reward. Prints, per variant, the share
of negative weights, whether the early-end warning fires, and how many runs' mean policy
balances >= 90% of the cap. ``--scratch`` trains from scratch on the unflipped session instead.

    python scripts/flipped_preference.py --seeds 0,1,2,3,4 --runs 10 --episodes 30
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

VARIANTS = {
    "soap paper": ("soap", {"update": "paper", "green_light": False, "absorbing": False}),
    "soap paper + absorbing": ("soap", {"update": "paper", "green_light": False, "absorbing": True}),
    "soap bounded": ("soap", {"update": "bounded", "green_light": False, "absorbing": False}),
    "soap bounded + green light": ("soap", {"update": "bounded", "green_light": True, "absorbing": False}),
    "soap bounded + green light + absorbing": ("soap", {"update": "bounded", "green_light": True,
                                                        "absorbing": True}),
    "bt": ("bt", {"green_light": False, "absorbing": False}),
    "bt + green light": ("bt", {"green_light": True, "absorbing": False}),
    "bt + green light + absorbing": ("bt", {"green_light": True, "absorbing": True}),
    "perceptron": ("perceptron", {"absorbing": False}),
    "reirl": ("reirl", {"absorbing": False}),
    "reirl + absorbing": ("reirl", {"absorbing": True}),
}


def main() -> None:
    """Run the measurement and print one line per seed and variant, then the totals."""
    import soaprl.api as api
    from soaprl.objectives.early_end import early_end_warning
    from soaprl.objectives.learners import get_learner
    from soaprl.rl.training import run_training_many
    from soaprl.task import get_task
    from soaprl.teaching import TeachConfig, teach

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--criterion", default=None, help="the teacher's preference criterion")
    parser.add_argument("--scratch", action="store_true",
                        help="RL from scratch on the unflipped session (--episodes 300)")
    args = parser.parse_args()
    spec = get_task("cartpole").reward_features()
    totals = {name: 0 for name in VARIANTS}
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            result = teach(TeachConfig(teacher="noisy", seed=seed, max_episodes=60,
                                       criterion=args.criterion), Path(tmp) / f"{seed}.db")
            session = result.session
            if not args.scratch:
                last = session.episodes[-1]
                session = replace(session, episodes=(*session.episodes[:-1], replace(last, preference=-1)))
            print(f"seed {seed}: {len(session.episodes)} episodes, lengths "
                  f"{[e.length for e in session.episodes]}", flush=True)
            for name, (method, options) in VARIANTS.items():
                reward = get_learner(method, options).learn([session], spec)
                config = api.train_config(
                    "cartpole", reward=reward, scenario="nominal-run1", episodes=args.episodes,
                    init_policy=None if args.scratch else session, seed=seed, eval_every=10)
                if not args.scratch:
                    config = replace(config, roll_out_start=True)
                finals = [int(r.eval_steps[-1]) for r in run_training_many(config, range(args.runs))]
                ok = sum(f >= 0.9 * 5000 for f in finals)
                totals[name] += ok
                warn = early_end_warning(reward, [session]) is not None
                print(f"  {name:40s} weights<0 {np.mean(reward.effective_w < 0):4.2f}  "
                      f"warning {warn!s:5s}  balanced {ok}/{args.runs}", flush=True)
    for name, ok in totals.items():
        print(f"{name:40s} {ok}/{args.runs * len(seeds)}")


if __name__ == "__main__":
    main()
