"""How long taught policies balance in each transfer scenario (the measurement behind them).

    OMP_NUM_THREADS=1 python benchmarks/taught_policy_scenarios.py [--seeds 5]

For each teacher seed, the simulated `noisy` teacher teaches the paper's two chained runs
(s0 = [0, 0, 0, 0.01], then [0, 0, 0, -0.6] with w chained; the policy starts afresh in the
second run, the default). The second run's taught policy is then rolled out without
exploration in every scenario of :mod:`soaprl.tasks.cartpole.scenarios`; the table gives steps balanced.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
from soaprl.tasks.cartpole.rollout import make_cartpole_rollout
from soaprl.tasks.cartpole.scenarios import SCENARIOS
from soaprl.teaching import TeachConfig, teach


def main() -> None:
    """Teach, then print the steps-balanced table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    thetas = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            first = teach(TeachConfig(seed=seed, env_options={"init_state": PAPER_INIT_STATES[0]}),
                          Path(tmp) / f"{seed}-1.db")
            second = teach(
                TeachConfig(seed=seed, env_options={"init_state": PAPER_INIT_STATES[1]}),
                Path(tmp) / f"{seed}-2.db", init_reward=first.reward,
            )
            thetas.append(second.policy.theta.reshape(-1))
            print(f"seed {seed}: taught in {len(first.session.episodes)} + "
                  f"{len(second.session.episodes)} episodes")
    print(f"\n| scenario | s0 | masses | steps balanced, seeds 0-{args.seeds - 1} | at 5000 |")
    print("|---|---|---|---|---|")
    for name in SCENARIOS:
        sc = SCENARIOS[name]
        rollout = make_cartpole_rollout(dict(sc.env_options))
        steps = [rollout.run(t).steps for t in thetas]
        masses = {k: v for k, v in sc.env_options.items() if k != "init_state"}
        print(f"| {name} | {list(sc.env_options['init_state'])} | {masses or 'nominal'} | {steps} "
              f"(median {int(np.median(steps))}) | {sum(s >= 5000 for s in steps)}/{len(steps)} |")


if __name__ == "__main__":
    main()
