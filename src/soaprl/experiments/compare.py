"""Compare whatever a results store holds: engines, rewards and searches side by side.

``soaprl train`` stores every run (of any engine: PoWER, CEM, SB3's SAC or PPO) as a train
job whose payload is the whole `TrainConfig`. `stored_curves`
groups a store's runs into curves (one per task, scenario, engine or search, reward and
budget) and `plot_stored_runs` draws them with the reproduction's figure code: the
executed episodes on the left, the policy evaluated without exploration on the right, both
as the env's own return.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.rl.training import RunResult
from soaprl.store.results import ResultsStore

#: How a curve names its engine: the linear engine by its search method.
ENGINE_LABELS = {"sb3-sac": "SAC", "sb3-ppo": "PPO", "power": "PoWER", "cem": "CEM"}


@dataclass(frozen=True)
class StoredCurve:
    """The runs of one training config found in a results store."""

    task: str
    """Task name (or task-file path) as the config names it."""
    scenario: str
    """Scenario name."""
    engine: str
    """``PoWER``, ``CEM``, ``SAC`` or ``PPO``."""
    reward: str
    """Reward label (``baseline``, ``soap``, ...)."""
    reuse: bool
    """The search started from a taught policy."""
    runs: tuple[RunResult, ...]
    """The runs, by run index."""

    @property
    def label(self) -> str:
        """Legend label, e.g. ``SAC soap`` or ``PoWER baseline (reuse)``."""
        return f"{self.engine} {self.reward}" + (" (reuse)" if self.reuse else "")


def stored_curves(path: str | Path, *, scenario: str | None = None) -> list[StoredCurve]:
    """Every train config's runs in the store at ``path`` (optionally of one scenario)."""
    path = Path(path)
    if not path.is_file():
        raise SoaprlError(f"{path}: no such results file")
    groups: dict[str, list[tuple[dict, RunResult]]] = defaultdict(list)
    with ResultsStore(path, create=False) as store:
        for row in store.rows(kind="train"):
            config = row["payload"]["config"]
            if scenario is not None and config.get("scenario") != scenario:
                continue
            # One curve per config: the payload minus the run index.
            key = row["payload"]["config"]
            groups[repr(sorted(key.items()))].append((config, RunResult.from_dict(row["result"])))
    curves = []
    for members in groups.values():
        config = members[0][0]
        engine = config.get("engine", "linear")
        name = ENGINE_LABELS.get(config["method"] if engine == "linear" else engine, engine)
        runs = tuple(sorted((r for _, r in members), key=lambda r: r.run_index))
        curves.append(StoredCurve(task=str(config["task"]), scenario=str(config["scenario"]),
                                  engine=name, reward=str(config.get("reward_name", "baseline")),
                                  reuse=config.get("init_theta") is not None, runs=runs))
    return sorted(curves, key=lambda c: (c.scenario, c.engine, c.reward, c.reuse))


def plot_stored_runs(
    path: str | Path, out_stem: str | Path, *, scenario: str | None = None, title: str | None = None,
) -> list[Path]:
    """Draw every stored curve (executed and evaluated env returns); PNG and SVG paths."""
    from soaprl.experiments.figures import CurveData, plot_curves

    curves = stored_curves(path, scenario=scenario)
    if not curves:
        raise SoaprlError(f"{path}: no training runs stored" + (f" for scenario {scenario!r}"
                                                                 if scenario else ""))
    executed, evaluated = [], []
    for c in curves:
        # Runs of one config share their length; the shortest guards a store edited by hand.
        n = min(r.env_returns.size for r in c.runs)
        k = min(r.eval_env_returns.size for r in c.runs)
        # reward=label: matplotlib's colour cycle tells engines apart (figures colours rewards).
        executed.append(CurveData(c.label, c.label, c.label, c.reuse,
                                  np.stack([r.env_returns[:n] for r in c.runs])))
        evaluated.append(CurveData(c.label, c.label, c.label, c.reuse,
                                   np.stack([r.eval_env_returns[:k] for r in c.runs]),
                                   x=c.runs[0].eval_episodes[:k]))
    scenarios = sorted({c.scenario for c in curves})
    return plot_curves(executed, Path(out_stem), evaluated=evaluated,
                       title=title or f"{Path(curves[0].task).stem}: {', '.join(scenarios)}",
                       ylabel="env return")
