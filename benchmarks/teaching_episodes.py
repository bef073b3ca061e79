"""Episodes a simulated teacher needs to teach the cart-pole to balance 5000 steps.

The paper's protocol: run 1 from s0 = [0, 0, 0, 0.01]; run 2 from s0 = [0, 0, 0, -0.6] with
w_1 from run 1's reward, policy afresh. Prints, per teacher and credit-assignment setting,
the episode counts per seed, the median, and how many seeds balanced within the budget
(40 episodes for run 1, 60 for run 2).

    python benchmarks/teaching_episodes.py [--seeds 10]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from soaprl.coach import CoachConfig
from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
from soaprl.teaching import TeachConfig, teach

BUDGETS = (40, 60)


def count(teacher: str, seed: int, coach: CoachConfig, out: Path) -> tuple[int, int]:
    """Episodes of run 1 and run 2 (budget + 1 when the run did not balance)."""
    reward, counts = None, []
    for run, (s0, budget) in enumerate(zip(PAPER_INIT_STATES, BUDGETS, strict=True), start=1):
        cfg = TeachConfig(teacher=teacher, seed=seed, coach=coach, max_episodes=budget,
                          env_options={"init_state": s0})
        r = teach(cfg, out / f"{teacher}-{seed}-{run}-{id(coach)}.db", init_reward=reward)
        reward = r.reward
        eps = r.session.episodes
        counts.append(len(eps) if eps[-1].length >= 5000 else budget + 1)
    return counts[0], counts[1]


def main() -> None:
    """Run the grid and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--teacher", action="append", default=None,
                        help="only these teacher presets (repeatable; default: all rows)")
    args = parser.parse_args()
    settings = [
        ("noisy", "auto (off: no delay)", CoachConfig()),
        ("human-like", "on (0.1-0.3 s)", CoachConfig()),
        ("human-like", "off", CoachConfig.without_credit_assignment()),
        # It corrects the present state it predicts, so COACH credits the present step.
        ("human-like-anticipating", "auto (off: anticipates)", CoachConfig()),
    ]
    if args.teacher:
        settings = [s for s in settings if s[0] in args.teacher]
    with tempfile.TemporaryDirectory() as tmp:
        for teacher, label, coach in settings:
            t0 = time.time()
            runs = [count(teacher, s, coach, Path(tmp)) for s in range(args.seeds)]
            for i, budget in enumerate(BUDGETS):
                n = np.array([r[i] for r in runs])
                ok = int(np.sum(n <= budget))
                shown = ["-" if v > budget else str(v) for v in n]
                print(f"{teacher:24s} credit {label:20s} run {i + 1}: median {np.median(n):5.1f} "
                      f"episodes, balanced within {budget} in {ok}/{args.seeds} seeds  "
                      f"[{' '.join(shown)}]", flush=True)
            print(f"  ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
