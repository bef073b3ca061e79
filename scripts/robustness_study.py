"""The robustness study (issue 17): share of taught sessions whose learned reward, used by RL, does the task.

    OMP_NUM_THREADS=1 python scripts/robustness_study.py [--tasks cartpole,pendulum,mountain-car]
        [--seeds 20] [--episodes 1000] [--conditions mistake-0,...] [--workers 2] [--out runs/robustness]

Per task: teacher conditions (mistake-0/5/10/20 and B-Pref's presets) x teacher seeds; every
registered learner with and without the absorbing end (where the learner has the setting),
plus the env's own reward; RL from scratch and from the taught policy; the final mean policy
judged by the task's success test. Writes ``OUT/TASK/results.db`` (every job; a re-run resumes),
``OUT/TASK/robustness.json`` (config, seeds, versions, every row, the shares) and
``OUT/TASK/robustness.png`` (one figure per task) and ``OUT/TASK/robustness.md`` (the shares as a
table). See docs/robustness.md.

The cart-pole is taught as in the paper (two chained runs, 40 + 60 episodes at most) and
judged on its ``nominal`` scenario (the second run's start); the examples with 100 episodes at
most, judged on their teaching env. At the end each task prints the CPU seconds of each stage
and a linear projection to ``--project-seeds`` seeds x ``--project-episodes`` episodes on
``--workers`` processes (RL scaled by seeds x episodes, teaching and rewards by seeds, rewards
also by ``--project-learners`` reward rows). The conditions are not scaled: run the ones to
project.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
TASKS = {
    "cartpole": "cartpole",
    "pendulum": str(REPO / "examples" / "pendulum" / "pendulum.toml"),
    "mountain-car": str(REPO / "examples" / "mountain_car" / "mountain_car.toml"),
}


def teaching_runs(task: str) -> tuple[dict, ...]:
    """The chained teaching runs of one session of ``task``."""
    if task == "cartpole":
        from soaprl.tasks.cartpole.env import PAPER_INIT_STATES

        return ({"max_episodes": 40, "env_options": {"init_state": tuple(PAPER_INIT_STATES[0])}},
                {"max_episodes": 60, "env_options": {"init_state": tuple(PAPER_INIT_STATES[1])}})
    return ({"max_episodes": 100},)


def main() -> None:
    """Run the study per task; print the shares and where the files are."""
    from soaprl.experiments.robustness import CONDITIONS, StudyConfig, plot, run_study, table

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--conditions", default=",".join(CONDITIONS))
    parser.add_argument("--learners", default=None,
                        help="comma-separated learner or variant names (default: DEFAULT_REWARDS)")
    parser.add_argument("--starts", default="scratch,reuse")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "robustness")
    parser.add_argument("--project-seeds", type=int, default=20)
    parser.add_argument("--project-episodes", type=int, default=1000)
    parser.add_argument("--project-learners", type=int, default=None,
                        help="reward rows of the projected study (default: as run)")
    args = parser.parse_args()
    from soaprl.executors import LocalExecutor

    executor = LocalExecutor(args.workers)
    try:
        for name in args.tasks.split(","):
            if name not in TASKS:
                raise SystemExit(f"error: unknown task {name!r}; choose from {', '.join(TASKS)}")
            cfg = StudyConfig(
                task=TASKS[name], teaching_runs=teaching_runs(name),
                conditions=tuple(args.conditions.split(",")), seeds=args.seeds,
                learners=None if args.learners is None else tuple(args.learners.split(",")),
                starts=tuple(args.starts.split(",")), episodes=args.episodes)
            out = args.out / name
            t0 = time.time()
            summary = run_study(cfg, out, executor, log=lambda m, n=name: print(f"  {n}: {m}", flush=True))
            figure = plot(summary, out / "robustness.png")
            (out / "robustness.md").write_text(table(summary))
            print(f"{name}: {len(summary['rows'])} RL results in {time.time() - t0:.0f} s -> {figure}")
            if summary["unsupported"]:
                print(f"  no absorbing variant (learner, absorbing): {summary['unsupported']}")
            for s in summary["shares"]:
                print(f"  {s['reward']:10s} absorbing={'on ' if s['absorbing'] else 'off'} {s['start']:7s} "
                      f"{s['condition']:16s} {s['solved']}/{s['sessions']}")
            print(json.dumps({"task": name, "seconds": summary["seconds"],
                              "job_seconds": summary["job_seconds"]}))
            js = summary["job_seconds"]
            seeds = args.project_seeds / args.seeds
            learners = len(cfg.learner_list)
            have = learners * len(cfg.absorbing) - len(summary["unsupported"])
            want = (args.project_learners or learners) * len(cfg.absorbing)
            cells = (want + cfg.baseline) / (have + cfg.baseline)
            projected = (js["teaching"] * seeds + js["rewards"] * seeds * want / max(have, 1)
                         + js["rl"] * seeds * cells * args.project_episodes / args.episodes
                         + js["verdicts"] * seeds * cells) / args.workers
            print(f"  projected: {args.project_seeds} seeds x {args.project_episodes} episodes, "
                  f"{args.project_learners or learners} reward rows x absorbing on/off: "
                  f"{projected / 3600:.1f} h on "
                  f"{args.workers} workers (linear in the job seconds measured here, under this run's "
                  "load; episode lengths change as runs learn)")
    finally:
        executor.close()


if __name__ == "__main__":
    main()
