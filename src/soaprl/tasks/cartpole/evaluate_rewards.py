"""Measure the four learners against the engineered cart-pole reward over teacher seeds.

For each teacher seed: teach the paper's two chained SOAP runs with the simulated teacher
(s0 = [0, 0, 0, 0.01], then s0 = [0, 0, 0, -0.6] with w_1 = the first run's reward), learn
a reward with every method from both sessions, and compare it with the baseline (+1 per
step while the pole is up):

- ``epic``: EPIC distance over the documented state distribution (metrics module);
- ``rho_rollouts``: Spearman's rho of returns on held-out rollouts: the two taught
  policies, with their weights perturbed (relative noise ``noise_scales``), from random
  start states (uniform in +-0.05, the env's default, never used in teaching);
- ``rho_other_seeds``: Spearman's rho of returns on the taught episodes of all other seeds.

A ``random`` row (w ~ N(0, 1) over the same features) gives the chance level, and the
least-squares fit of the baseline over the features the best EPIC these features allow.

Run: ``python -m soaprl.tasks.cartpole.evaluate_rewards --seeds 10 --out runs/objectives-eval``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.learners import get_learner, learner_names
from soaprl.objectives.metrics import (
    ReferenceReward,
    StateReward,
    baseline_for,
    epic_distance,
    return_rank_correlation,
)
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session

#: The paper's two teaching start states and the demo's episode caps per run.
RUNS = (((0.0, 0.0, 0.0, 0.01), 40), ((0.0, 0.0, 0.0, -0.6), 60))


@dataclass(frozen=True)
class EvalConfig:
    """What to measure."""

    seeds: tuple[int, ...] = tuple(range(10))
    """Teacher seeds."""
    teacher: str = "noisy"
    """Simulated teacher preset."""
    out: str = "runs/objectives-eval"
    """Directory for the session files, rewards and results."""
    epic_states: int = 20000
    """States drawn from the documented distribution for EPIC."""
    epic_seed: int = 12345
    """Seed of those states (the same states for every method and seed)."""
    noise_scales: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0)
    """Relative perturbations of the taught policies for the held-out rollouts."""
    rollouts_per_scale: int = 4
    """Rollouts per (taught policy, noise scale)."""
    reuse_sessions: bool = True
    """Reuse session files already in ``out`` (same seed and teacher) instead of teaching."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def teach_seed(seed: int, teacher: str, out: Path, reuse: bool) -> list[Session]:
    """The paper's two chained runs for one teacher seed; returns both sessions."""
    from soaprl.store.sessions import read_session
    from soaprl.teaching import TeachConfig, teach

    out.mkdir(parents=True, exist_ok=True)
    sessions: list[Session] = []
    reward: LinearReward | None = None
    for run, (s0, cap) in enumerate(RUNS, start=1):
        path = out / f"cartpole-{teacher}-seed{seed}-run{run}.db"
        if reuse and path.exists():
            session = read_session(path)
            reward = get_learner("soap").learn([*sessions, session], _spec())
        else:
            path.unlink(missing_ok=True)
            cfg = TeachConfig(teacher=teacher, seed=seed, max_episodes=cap,
                              env_options={"init_state": list(s0)})
            result = teach(cfg, path, init_reward=reward)
            session, reward = result.session, result.reward
        sessions.append(session)
    return sessions


def heldout_rollouts(
    sessions: Sequence[Session], config: EvalConfig, rng: np.random.Generator
) -> list[np.ndarray]:
    """State arrays of the perturbed taught policies from random start states."""
    from soaprl.policy import LinearPolicy
    from soaprl.task import get_task

    task = get_task("cartpole")
    env = task.make_env()  # init_state None: uniform start in +-0.05
    spec = task.policy_features()
    rollouts = []
    for s in sessions:
        if s.policy_theta is None:
            continue
        theta = np.asarray(s.policy_theta, dtype=np.float64)
        rms = float(np.sqrt(np.mean(theta * theta))) or 1.0
        for scale in config.noise_scales:
            for _ in range(config.rollouts_per_scale):
                noisy = theta + scale * rms * rng.standard_normal(theta.shape)
                policy = LinearPolicy(spec, noisy)
                obs, _ = env.reset(seed=int(rng.integers(2**31)))
                states = []
                while True:
                    states.append(obs)
                    obs, _, terminated, truncated, _ = env.step(policy.predict(obs))
                    if terminated or truncated:
                        break
                rollouts.append(np.array(states))
    return rollouts


def evaluate(config: EvalConfig, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Teach, learn, measure; returns per-seed rows and per-method summaries."""
    from soaprl.task import get_task

    def say(msg: str) -> None:
        if log is not None:
            log(msg)

    out = Path(config.out)
    spec = _spec()
    base = baseline_for("cartpole")
    epic_states = base.states(np.random.default_rng(config.epic_seed), config.epic_states)
    t0 = time.time()
    all_sessions: dict[int, list[Session]] = {}
    for seed in config.seeds:
        all_sessions[seed] = teach_seed(seed, config.teacher, out / "sessions", config.reuse_sessions)
        eps = [len(s.episodes) for s in all_sessions[seed]]
        say(f"seed {seed}: taught ({eps[0]} + {eps[1]} episodes) [{time.time() - t0:.0f} s]")
    methods = [*learner_names(), "random"]
    rows = []
    for seed in config.seeds:
        sessions = all_sessions[seed]
        rng = np.random.default_rng([seed, 7])
        rollouts = heldout_rollouts(sessions, config, rng)
        others = [ep.states for k, ss in all_sessions.items() if k != seed for s in ss
                  for ep in s.episodes]
        for method in methods:
            if method == "random":
                reward = LinearReward(spec, rng.standard_normal(spec.n_features), "cartpole",
                                      method="random")
            else:
                reward = get_learner(method).learn(sessions, spec)
                reward.save(out / "rewards" / f"seed{seed}-{method}.json")
            row = {
                "seed": seed,
                "method": method,
                "epic": epic_distance(reward, base.reward, epic_states),
                "rho_rollouts": _rho(reward, base.reward, rollouts),
                "rho_other_seeds": _rho(reward, base.reward, others),
            }
            stop = reward.config.get("stop")
            if isinstance(stop, dict):
                row["stop"] = f"{stop['reason']}@{stop['iterations']}"
            rows.append(row)
        lengths = [len(r) for r in rollouts]
        say(f"seed {seed}: measured ({len(rollouts)} held-out rollouts, {min(lengths)}-"
            f"{max(lengths)} steps) [{time.time() - t0:.0f} s]")
    summary = {}
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        summary[method] = {
            key: _stats([r[key] for r in mine if r[key] is not None])
            for key in ("epic", "rho_rollouts", "rho_other_seeds")
        }
    task = get_task("cartpole")
    return {
        "best_fit_epic": best_fit_epic(spec, base, config),
        "config": config.to_dict(),
        "task": task.name,
        "baseline": base.description,
        "seconds": round(time.time() - t0, 1),
        "rows": rows,
        "summary": summary,
    }


def best_fit_epic(spec: RBFSpec, base: ReferenceReward, config: EvalConfig) -> float:
    """EPIC of the least-squares fit of the baseline over the features: the floor for them.

    Fitted on one draw of the EPIC distribution and measured on another, so it is what the
    best reward over these features could reach, not a learner's result.
    """
    fit_states = base.states(np.random.default_rng(config.epic_seed + 1), config.epic_states)
    w, *_ = np.linalg.lstsq(spec.batch(fit_states), base.reward(fit_states), rcond=None)
    test_states = base.states(np.random.default_rng(config.epic_seed), config.epic_states)
    return epic_distance(LinearReward(spec, w, "cartpole"), base.reward, test_states)


def markdown_table(result: dict[str, Any]) -> str:
    """The per-method summary as a Markdown table (mean +- std [min, max] over seeds)."""
    lines = [
        "| method | EPIC to baseline | rho, held-out rollouts | rho, other seeds' episodes |",
        "|---|---|---|---|",
    ]
    for method, stats in result["summary"].items():
        cells = [
            f"{s['mean']:.3f} ± {s['std']:.3f} [{s['min']:.3f}, {s['max']:.3f}]"
            if s["n"]
            else "n/a"
            for s in (stats["epic"], stats["rho_rollouts"], stats["rho_other_seeds"])
        ]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    if "best_fit_epic" in result:
        lines.append(f"| least-squares fit of the baseline (floor) | {result['best_fit_epic']:.3f}"
                     " | | |")
    return "\n".join(lines)


def _spec() -> RBFSpec:
    from soaprl.task import get_task

    return get_task("cartpole").reward_features()


def _rho(
    reward: LinearReward, baseline: StateReward, rollouts: Sequence[np.ndarray]
) -> float | None:
    try:
        return return_rank_correlation(reward, baseline, rollouts)
    except SoaprlError:
        return None  # constant returns: rho undefined


def _stats(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"n": 0}
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1
            else 0.0, "min": float(v.min()), "max": float(v.max())}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m soaprl.tasks.cartpole.evaluate_rewards [--seeds N] [--out DIR]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="teacher seeds 0..N-1")
    parser.add_argument("--teacher", default="noisy")
    parser.add_argument("--out", default="runs/objectives-eval")
    parser.add_argument("--fresh", action="store_true", help="re-teach even if sessions exist")
    args = parser.parse_args(argv)
    config = EvalConfig(seeds=tuple(range(args.seeds)), teacher=args.teacher, out=args.out,
                        reuse_sessions=not args.fresh)
    try:
        result = evaluate(config, log=lambda m: print(m, file=sys.stderr))
    except SoaprlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(result, indent=1, allow_nan=False))
    print(markdown_table(result))
    print(f"\nresults: {out / 'results.json'} ({result['seconds']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
