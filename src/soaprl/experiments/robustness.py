"""The robustness study: how often a learned reward, used by RL, still does the task under a noisy teacher.

For each task, teacher condition (preference-mistake rates and the B-Pref presets of
`soaprl.teachers.base`) and teacher seed, a session is taught; a reward is learned from
it by every learner (`soaprl.objectives.learners.learner_names`), with and without the
absorbing end of episode; RL runs under that reward from scratch and from the taught policy;
the final mean policy is rolled out once on the teaching env and judged by the task's own
success test ([`soaprl.task.Task.solved`][soaprl.task.Task.solved], the simulated teacher's green light). The
result is the share of sessions whose RL result does the task, per task x learner x absorbing
x start x condition.

Four stages of jobs, all through `JobRunner` and one results
store (so an interrupted study resumes, and finished jobs are never recomputed):

1. ``teach`` (the core teaching job, `soaprl.experiments.jobs.run_teaching`);
2. `run_learn`: one reward per (stage, learner, absorbing);
3. ``train`` (the core RL job; the cart-pole's go through its lane-batched path);
4. `run_verdict`: the final policies of one stage rolled out and judged.

Reward rows: a row is a registered learner (its default options) or one of `VARIANTS`,
a learner with fixed options, so SOAP's paper update and the recommended robust setting
(bounded step + green light) are separate rows, and Bradley-Terry with and without the green
light; the default rows are `DEFAULT_REWARDS`.

Absorbing end: the setting is forwarded to a learner as its ``absorbing`` option when the
learner's config has that field; a learner without it has no absorbing variant, and its
absorbing cells are recorded as unsupported (no numbers are made up for them).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.executors import Executor
from soaprl.experiments.jobs import teaching_payload, train_payload
from soaprl.experiments.runner import JobRunner, Progress
from soaprl.store.results import ResultsStore, job_key
from soaprl.teachers.base import BPREF_PRESETS, PRESETS

#: Study file format (the JSON `run_study` writes). 2: reward rows may be variants
#: (`VARIANTS`), recorded with their learner and options in ``config["variants"]``.
FORMAT = 2
#: The teacher conditions: the plain mistake rates, then B-Pref's presets.
CONDITIONS = ("mistake-0", "mistake-5", "mistake-10", "mistake-20", *BPREF_PRESETS)
#: RL starts: from zero weights, and from the taught policy (the reuse protocol).
STARTS = ("scratch", "reuse")
#: The env's own reward, run beside the learned ones as the reference row.
BASELINE = "baseline"
#: Reward rows that are one learner with fixed options: row name -> (learner, options).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "soap-paper": ("soap", {"update": "paper", "green_light": False}),
    "soap-robust": ("soap", {"update": "bounded", "green_light": True}),  # RECOMMENDED_SOAP
    "bt-plain": ("bt", {"green_light": False}),
    "bt-green": ("bt", {"green_light": True}),
    # SOAP's paper update with the green light's pairs: what Bradley-Terry with the green light
    # amounts to on these sessions (issue 26), so the win is attributed to its two parts.
    "soap-paper-green": ("soap", {"update": "paper", "green_light": True}),
}
#: The rows studied by default: all five learners, SOAP in its three settings (paper update,
#: paper update + green light, bounded step + green light) and Bradley-Terry in two.
DEFAULT_REWARDS = ("soap-paper", "soap-paper-green", "soap-robust", "reirl", "reirlp", "perceptron",
                   "bt-plain", "bt-green")
#: What a learned reward is, beside its row (`reward_kind`): under all-zero weights every
#: rollout ties (the policy stays or drifts by chance), one that pays only the absorbing end
#: judges nothing but when an episode ends; counting them with the learned rows misattributes.
REWARD_KINDS = ("learned", "zero", "end-only")


def reward_kind(reward: Mapping[str, Any] | None) -> str:
    """``zero`` (w = 0 and no absorbing weight), ``end-only`` (w = 0, absorbing weight != 0),
    else ``learned``; the env's own reward (None) is ``learned``."""
    if reward is None:
        return "learned"
    w = np.asarray(reward.get("w", []), dtype=float)
    w_abs = (reward.get("absorbing") or {}).get("w")
    if np.any(w != 0):
        return "learned"
    return "end-only" if w_abs not in (None, 0, 0.0) else "zero"


def resolve_reward(name: str, options: Mapping[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """(learner, options) of a reward row: a variant's, else the registered learner's defaults;
    ``options`` (the study's per-row options) override."""
    learner, base = VARIANTS.get(name, (name, {}))
    return learner, {**base, **dict(options or {})}


@dataclass(frozen=True)
class StudyConfig:
    """One robustness study (every field recorded in the output)."""

    task: str
    """Task name or task-file path."""
    teaching_runs: tuple[Mapping[str, Any], ...] = ({"max_episodes": 100},)
    """The chained teaching runs of one session (``max_episodes``, optional ``env_options``);
    the teacher seed fills each run's ``seed``."""
    conditions: tuple[str, ...] = CONDITIONS
    """Teacher presets (`soaprl.teachers.base.PRESETS` names)."""
    seeds: int = 20
    """Teacher seeds 0 .. seeds - 1 per condition."""
    learners: tuple[str, ...] | None = None
    """Reward rows: learner names or `VARIANTS` names (None: `DEFAULT_REWARDS`)."""
    absorbing: tuple[bool, ...] = (False, True)
    """The absorbing-end settings to learn with."""
    starts: tuple[str, ...] = STARTS
    """RL starts: ``scratch``, ``reuse``."""
    baseline: bool = True
    """Also run RL under the env's own reward (no learner, no absorbing setting)."""
    episodes: int = 1000
    """RL episodes per run."""
    method: str = "power"
    """Policy search method."""
    scenario: str | None = None
    """Where RL runs and the result is judged (None: the task's first scenario)."""
    rl_seed: int = 0
    """Root seed of the RL runs; run index = the teacher seed."""
    learner_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Options per reward row (the learner's config fields; over a variant's own)."""

    def __post_init__(self) -> None:
        unknown = [c for c in self.conditions if c not in PRESETS]
        if unknown:
            raise SoaprlError(f"unknown teacher condition(s) {', '.join(unknown)}; choose from "
                              f"{', '.join(PRESETS)}")
        if self.seeds < 1 or self.episodes < 1:
            raise SoaprlError("robustness study: seeds >= 1 and episodes >= 1 required")
        bad = [s for s in self.starts if s not in STARTS]
        if bad:
            raise SoaprlError(f"unknown start(s) {', '.join(bad)}; choose from {', '.join(STARTS)}")

    @property
    def learner_list(self) -> tuple[str, ...]:
        """The reward rows studied (learner or variant names)."""
        from soaprl.objectives.learners import learner_names

        names = DEFAULT_REWARDS if self.learners is None else self.learners
        known = set(learner_names()) | set(VARIANTS)
        bad = [n for n in names if n not in known]
        if bad:
            raise SoaprlError(f"unknown learner(s) {', '.join(bad)}; choose from {', '.join(sorted(known))}")
        return tuple(names)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        d = dataclasses.asdict(self)
        d["learners"] = list(self.learner_list)
        d["variants"] = {n: {"learner": VARIANTS[n][0], "options": VARIANTS[n][1]}
                         for n in d["learners"] if n in VARIANTS}
        d["teaching_runs"] = [dict(r) for r in self.teaching_runs]
        return d


def canonical_teacher(name: str) -> str:
    """The first preset with the same settings as ``name`` (``bpref-oracle`` is ``mistake-0``),
    so identical teachers share one teaching job."""
    for other, noise in PRESETS.items():
        if noise == PRESETS[name]:
            return other
    return name


def learner_setting(learner: str, absorbing: bool,
                    options: Mapping[str, Any] | None = None) -> dict[str, Any] | None:
    """The learner's options with the absorbing setting, or None if it has no absorbing variant."""
    from soaprl.objectives.learners import get_learner

    config = get_learner(learner).config
    names = {f.name for f in dataclasses.fields(config)} if dataclasses.is_dataclass(config) else set()
    opts = dict(options or {})
    if "absorbing" in names:
        opts["absorbing"] = bool(absorbing)
    elif absorbing:
        return None
    return opts


def run_learn(job: dict[str, Any]) -> dict[str, Any]:
    """Learn one reward from a teaching stage's sessions (job kind ``...robustness:run_learn``)."""
    from soaprl.objectives.learners import get_learner
    from soaprl.store.sessions import read_session
    from soaprl.task import get_task

    p = job["payload"]
    task = get_task(p["task"])
    folder = Path(job["files"]["teaching"])
    sessions = [read_session(folder / f"run{k}.db") for k in range(1, int(p["runs"]) + 1)]
    start = time.time()
    reward = get_learner(p["learner"], p["options"]).learn(sessions, task.reward_features())
    return {"reward": reward.to_dict(), "seconds": time.time() - start}


def run_verdict(job: dict[str, Any]) -> dict[str, Any]:
    """Roll each policy out once on the scenario's env; the task's success test on each episode.

    A task with a compiled rollout (``Task.make_rollout``, what its RL trained and evaluated
    with) rolls out there, about 100x faster than stepping the env from Python; the episode the
    success test reads is that rollout's states with the policy's actions in them.
    """
    from soaprl.policy import LinearPolicy
    from soaprl.rl.rollout import outcome_episode
    from soaprl.task import get_task
    from soaprl.teaching import run_episode

    p = job["payload"]
    task = get_task(p["task"])
    spec = task.policy_features()
    policies = [LinearPolicy(spec, np.asarray(t, dtype=np.float64).reshape(-1, spec.n_features))
                for t in p["thetas"]]
    episodes = None
    if task.make_rollout is not None and p.get("rollout") == "compiled" and policies:
        rollout = task.make_rollout(dict(p["env_options"]), reward=None, max_steps=task.max_steps)
        # Only a rollout that takes the policy's own weights and records the states its
        # features read (the cart-pole's) gives the episode the success test would see; others
        # (the arm's records full simulator states) step the env.
        first = (rollout.run(policies[0].theta.reshape(-1), record=True)
                 if rollout.n_params == policies[0].theta.size else None)
        if first is not None and first.states is not None and first.states.shape[1:] == (spec.state_size,):
            episodes = [outcome_episode(first, policies[0])]
            episodes += [outcome_episode(rollout.run(pol.theta.reshape(-1), record=True), pol)
                         for pol in policies[1:]]
    if episodes is None:
        env = task.make_env(**dict(p["env_options"]))
        try:
            episodes = [run_episode(env, pol, None, None, 0) for pol in policies]
        finally:
            env.close()
    return {"verdicts": [{"solved": bool(task.solved(ep)), "length": ep.length,
                          "env_return": ep.baseline_return} for ep in episodes]}


def _job(payload: dict[str, Any], files: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"key": job_key(payload), "payload": payload, "files": files or {}}


@dataclass(frozen=True)
class _Cell:
    condition: str
    seed: int
    reward: str  # a learner or BASELINE
    absorbing: bool
    start: str


def _cells(cfg: StudyConfig) -> list[_Cell]:
    cells = []
    for c in cfg.conditions:
        for s in range(cfg.seeds):
            for start in cfg.starts:
                if cfg.baseline:
                    cells.append(_Cell(c, s, BASELINE, False, start))
                for learner in cfg.learner_list:
                    for a in cfg.absorbing:
                        cells.append(_Cell(c, s, learner, a, start))
    return cells


def run_study(cfg: StudyConfig, out: Path, executor: Executor, *, progress: Progress | None = None,
              log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run (or finish) the study into ``out`` (results.db, robustness.json); returns the summary."""
    from soaprl import __version__
    from soaprl.engine import ENGINE_VERSION
    from soaprl.rl.training import TrainConfig
    from soaprl.store.sessions import read_session
    from soaprl.task import get_task

    say = log or (lambda _m: None)
    out = Path(out)
    task = get_task(cfg.task)
    scenario = task.scenario(cfg.scenario)
    t0 = time.time()
    with ResultsStore(out / "results.db") as store:
        runner = JobRunner(store, executor, progress)
        # 1. teaching
        stages: dict[tuple[str, int], dict[str, Any]] = {}
        for c in cfg.conditions:
            teacher = canonical_teacher(c)
            for s in range(cfg.seeds):
                runs = [{**dict(r), "seed": s} for r in cfg.teaching_runs]
                payload = teaching_payload(cfg.task, teacher, runs)
                key = job_key(payload)
                name = f"{Path(cfg.task).stem}-{teacher}-seed{s}-{key[:10]}"
                stages[(c, s)] = _job(payload, {"out": str(out / "teaching" / name)})
        runner.run(list({j["key"]: j for j in stages.values()}.values()), "teaching")
        say(f"teaching: {len(stages)} sessions ({time.time() - t0:.0f} s)")
        taught = {k: store.get(j["key"]) for k, j in stages.items()}
        # 2. rewards
        learn: dict[tuple[str, int, str, bool], dict[str, Any]] = {}
        unsupported: set[tuple[str, bool]] = set()
        for (c, s), job in stages.items():
            for row in cfg.learner_list:
                learner, options = resolve_reward(row, cfg.learner_options.get(row))
                for a in cfg.absorbing:
                    opts = learner_setting(learner, a, options)
                    if opts is None:
                        unsupported.add((row, a))
                        continue
                    payload = {"kind": "soaprl.experiments.robustness:run_learn", "task": cfg.task,
                               "task_hash": task.source_hash, "teaching": job["key"],
                               "runs": len(cfg.teaching_runs), "learner": learner, "options": opts}
                    learn[(c, s, row, a)] = _job(payload, {"teaching": job["files"]["out"]})
        runner.run(list({j["key"]: j for j in learn.values()}.values()), "rewards")
        say(f"rewards: {len(learn)} ({time.time() - t0:.0f} s)")
        # 3. RL
        train: dict[_Cell, dict[str, Any]] = {}
        for cell in _cells(cfg):
            if cell.reward != BASELINE and (cell.reward, cell.absorbing) in unsupported:
                continue
            reward = None
            if cell.reward != BASELINE:
                learned = learn[(cell.condition, cell.seed, cell.reward, cell.absorbing)]
                reward = store.get(learned["key"])["reward"]
            theta = None
            if cell.start == "reuse":
                folder = Path(stages[(cell.condition, cell.seed)]["files"]["out"])
                session = read_session(folder / taught[(cell.condition, cell.seed)]["policy_session"],
                                       with_steps=False)
                theta = tuple(float(v) for v in session.policy_theta.reshape(-1))
            config = TrainConfig(task=cfg.task, scenario=scenario.name, reward=reward,
                                 reward_name=cell.reward, init_theta=theta, method=cfg.method,
                                 episodes=cfg.episodes, eval_every=cfg.episodes, seed=cfg.rl_seed)
            train[cell] = _job(train_payload(config, cell.seed))
        runner.run(list({j["key"]: j for j in train.values()}.values()), "RL runs")
        say(f"RL: {len(train)} runs ({time.time() - t0:.0f} s)")
        # 4. verdicts, one job per teaching stage
        by_stage: dict[tuple[str, int], list[_Cell]] = {}
        for cell in train:
            by_stage.setdefault((cell.condition, cell.seed), []).append(cell)
        verdict_jobs = {}
        for k, cells in by_stage.items():
            thetas = [store.get(train[cell]["key"])["final_theta"] for cell in cells]
            payload = {"kind": "soaprl.experiments.robustness:run_verdict", "task": cfg.task,
                       "task_hash": task.source_hash, "env_options": dict(scenario.env_options),
                       "thetas": thetas}
            if task.make_rollout is not None:
                payload["rollout"] = "compiled"  # in the key: verdicts of the env loop stay apart
            verdict_jobs[k] = _job(payload)
        runner.run(list({j["key"]: j for j in verdict_jobs.values()}.values()), "verdicts")
        # CPU seconds of each stage's jobs (the wall-time estimate of a larger study scales these).
        stage_seconds = {name: round(store.seconds({j["key"] for j in jobs.values()}), 1) for name, jobs in (
            ("teaching", stages), ("rewards", learn), ("rl", train), ("verdicts", verdict_jobs))}
        rows = []
        for k, cells in by_stage.items():
            verdicts = store.get(verdict_jobs[k]["key"])["verdicts"]
            t = taught[k]
            for cell, v in zip(cells, verdicts, strict=True):
                key = (cell.condition, cell.seed, cell.reward, cell.absorbing)
                learned = None if cell.reward == BASELINE else store.get(learn[key]["key"])["reward"]
                rows.append({"condition": cell.condition, "seed": cell.seed, "reward": cell.reward,
                             "absorbing": cell.absorbing, "start": cell.start, **v,
                             "reward_kind": reward_kind(learned),
                             "taught_solved": bool(t["solved"][-1]), "taught_episodes": t["episodes"]})
        curves = {f"{i}": np.asarray(store.get(train[cell]["key"])["steps"], dtype=np.uint16)
                  for i, cell in enumerate(c for cells in by_stage.values() for c in cells)}
    summary = {
        "format": FORMAT, "soaprl": __version__, "engine_version": ENGINE_VERSION,
        "task": task.name, "task_hash": task.source_hash, "scenario": scenario.name,
        "config": cfg.to_dict(), "unsupported": sorted([list(u) for u in unsupported]),
        "shares": shares(rows), "rows": rows, "seconds": round(time.time() - t0, 1),
        "job_seconds": stage_seconds,
    }
    (out / "robustness.json").write_text(json.dumps(summary, separators=(",", ":")) + "\n")
    write_rows(rows, out / "robustness-rows.csv.gz")
    # Per-run curves (steps of every executed episode), in the order of the rows.
    np.savez_compressed(out / "robustness-curves.npz", **curves)
    return summary


#: Columns of the per-session rows file, in order.
ROW_COLUMNS = ("condition", "seed", "reward", "reward_kind", "absorbing", "start", "solved", "length",
               "env_return", "taught_solved", "taught_episodes")


def write_rows(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """The per-session rows as gzipped CSV (one RL result a line; taught episodes joined by ``+``)."""
    import csv
    import gzip
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(ROW_COLUMNS)
    for r in rows:
        w.writerow([("+".join(str(e) for e in r[c]) if c == "taught_episodes" else
                     int(r[c]) if isinstance(r[c], bool) else r.get(c, "learned") if c == "reward_kind"
                     else r[c]) for c in ROW_COLUMNS])
    # No name and mtime 0 in the header: the same rows give the same bytes.
    with open(path, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as f:
        f.write(buf.getvalue().encode())
    return path


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Inverse of `write_rows`."""
    import csv
    import gzip
    import io

    with gzip.open(path, "rb") as f:
        text = f.read().decode()
    out = []
    for r in csv.DictReader(io.StringIO(text)):
        out.append({"condition": r["condition"], "seed": int(r["seed"]), "reward": r["reward"],
                    "reward_kind": r["reward_kind"], "absorbing": r["absorbing"] == "1",
                    "start": r["start"], "solved": r["solved"] == "1", "length": int(r["length"]),
                    "env_return": float(r["env_return"]), "taught_solved": r["taught_solved"] == "1",
                    "taught_episodes": [int(e) for e in r["taught_episodes"].split("+") if e]})
    return out


def shares(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Share of sessions whose RL result does the task, per (reward, absorbing, start, condition).

    Each share also counts its sessions by `reward_kind` (``zero``, ``end_only``: how many of
    them the row's learner gave a zero or an end-only reward) and how many of those did the task.
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["reward"], r["absorbing"], r["start"], r["condition"]), []).append(r)
    out = []
    for k, v in sorted(groups.items()):
        kinds = [r.get("reward_kind", "learned") for r in v]
        by_kind = {kd: [int(sum(r["solved"] for r, x in zip(v, kinds, strict=True) if x == kd)),
                        kinds.count(kd)] for kd in REWARD_KINDS if kd in kinds}
        out.append({"reward": k[0], "absorbing": k[1], "start": k[2], "condition": k[3],
                    "solved": int(sum(r["solved"] for r in v)), "sessions": len(v),
                    "share": float(np.mean([r["solved"] for r in v])), "by_kind": by_kind})
    return out


def plot(summary: Mapping[str, Any], path: Path) -> Path:
    """One figure per task: a heat map of the share per reward x condition, one panel per
    start x absorbing setting (a blank cell: not run or unsupported)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = summary["config"]
    conditions = list(cfg["conditions"])
    rewards = ([BASELINE] if cfg["baseline"] else []) + list(cfg["learners"])
    panels = [(s, a) for s in cfg["starts"] for a in cfg["absorbing"]]
    table = {(r["reward"], r["absorbing"], r["start"], r["condition"]): r["share"] for r in summary["shares"]}
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 + 2.6 * len(panels), 0.5 * len(rewards) + 2.2),
                             squeeze=False, sharey=True)
    for ax, (start, absorbing) in zip(axes[0], panels, strict=True):
        grid = np.full((len(rewards), len(conditions)), np.nan)
        for i, rw in enumerate(rewards):
            for j, c in enumerate(conditions):
                grid[i, j] = table.get((rw, False if rw == BASELINE else absorbing, start, c), np.nan)
        ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
        for i in range(len(rewards)):
            for j in range(len(conditions)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7,
                            color="white" if grid[i, j] < 0.6 else "black")
        ax.set_xticks(range(len(conditions)), conditions, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(rewards)), rewards, fontsize=8)
        ax.set_title(f"{start}, absorbing {'on' if absorbing else 'off'}", fontsize=9)
    seeds = cfg["seeds"]
    fig.suptitle(f"{summary['task']}: share of sessions whose RL result does the task "
                 f"({seeds} teacher seeds, {cfg['episodes']} episodes)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def table(summary: Mapping[str, Any]) -> str:
    """The shares as a Markdown table: a row per reward x absorbing setting, a column per
    start x condition ("solved/sessions"), and each row's total over the conditions."""
    cfg = summary["config"]
    conditions = list(cfg["conditions"])
    rewards = ([BASELINE] if cfg["baseline"] else []) + list(cfg["learners"])
    counts = {(r["reward"], r["absorbing"], r["start"], r["condition"]): (r["solved"], r["sessions"])
              for r in summary["shares"]}
    # The sessions whose learner gave a zero or end-only reward, counted apart in rows of their own.
    kinds = {(r["reward"], r["absorbing"], r["start"], r["condition"], kd): tuple(n)
             for r in summary["shares"] for kd, n in (r.get("by_kind") or {}).items()}
    labels = {"learned": "non-zero reward", "zero": "w = 0: every rollout ties",
              "end-only": "w = 0 but the absorbing end: pays only for ending"}
    head = ["reward", "absorbing"]
    for start in cfg["starts"]:
        head += [f"{start} {c}" for c in conditions] + [f"{start} all"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rw in rewards:
        for a in ([False] if rw == BASELINE else cfg["absorbing"]):
            cells = [rw, "-" if rw == BASELINE else ("on" if a else "off")]
            for start in cfg["starts"]:
                got = [counts.get((rw, a, start, c)) for c in conditions]
                cells += ["" if g is None else f"{g[0]}/{g[1]}" for g in got]
                done = [g for g in got if g is not None]
                cells.append(f"**{sum(g[0] for g in done)}/{sum(g[1] for g in done)}**" if done else "")
            lines.append("| " + " | ".join(cells) + " |")
            present = {kd for (r2, a2, _s, _c, kd) in kinds if (r2, a2) == (rw, a)}
            if present - {"learned"}:
                for kd in REWARD_KINDS:
                    if kd not in present:
                        continue
                    sub = [f"{rw}, of which: {labels[kd]}", cells[1]]
                    for start in cfg["starts"]:
                        got = [kinds.get((rw, a, start, c, kd)) for c in conditions]
                        sub += ["" if g is None else f"{g[0]}/{g[1]}" for g in got]
                        done = [g for g in got if g is not None]
                        sub.append(f"{sum(g[0] for g in done)}/{sum(g[1] for g in done)}" if done else "")
                    lines.append("| " + " | ".join(sub) + " |")
    return "\n".join(lines) + "\n"


def recompute(summary_path: Path, rows_path: Path) -> tuple[dict[str, Any], str]:
    """A study's summary with its shares recomputed from the per-session rows file, and its table.

    The committed robustness.json files keep the config and shares; the rows file
    (`write_rows`) is what every share and table is recomputed from.
    """
    summary = json.loads(Path(summary_path).read_text())
    rows = read_rows(Path(rows_path))
    summary = {**summary, "shares": shares(rows), "rows": rows}
    return summary, table(summary)


def overview(summaries: Mapping[str, Mapping[str, Any]], *, noisy: Sequence[str] = ()) -> str:
    """One Markdown table over several tasks' studies: per reward x absorbing, each task x
    start summed over its conditions, then (when `noisy` names conditions) the reuse start
    under those conditions over every task.

    A cell is ``solved/sessions``; where the row's learner gave some sessions a zero or an
    end-only reward, ``[w = 0: k/m]`` follows: m such sessions, k of them did the task (they
    keep or drift from the start policy whatever the reward says, so they are not the reward's).
    """
    tasks = list(summaries)
    first = next(iter(summaries.values()))["config"]
    rewards = ([BASELINE] if first["baseline"] else []) + list(first["learners"])
    starts = list(first["starts"])

    def cell(shares_: Sequence[Mapping[str, Any]]) -> str:
        if not shares_:
            return ""
        solved, n = sum(s["solved"] for s in shares_), sum(s["sessions"] for s in shares_)
        kinds = [s.get("by_kind") or {} for s in shares_]
        z_solved = sum(k.get(kd, [0, 0])[0] for k in kinds for kd in ("zero", "end-only"))
        z_n = sum(k.get(kd, [0, 0])[1] for k in kinds for kd in ("zero", "end-only"))
        return f"{solved}/{n}" + (f" [w = 0: {z_solved}/{z_n}]" if z_n else "")

    head = ["reward", "absorbing"] + [f"{t} {s}" for s in starts for t in tasks]
    if noisy:
        head.append(f"reuse, {', '.join(noisy)}, all tasks")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rw in rewards:
        for a in ([False] if rw == BASELINE else first["absorbing"]):
            cells = [rw, "-" if rw == BASELINE else ("on" if a else "off")]
            for s in starts:
                for t in tasks:
                    cells.append(cell([x for x in summaries[t]["shares"] if x["reward"] == rw
                                       and x["absorbing"] == a and x["start"] == s]))
            if noisy:
                cells.append(cell([x for t in tasks for x in summaries[t]["shares"]
                                   if x["reward"] == rw and x["absorbing"] == a
                                   and x["start"] == "reuse" and x["condition"] in noisy]))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
