"""The teacher-as-the-unit cart-pole study (issue 26): export its per-run data, recompute its tables.

    python scripts/teacher_study.py export RUN_DIR OUT --config A.toml --config B.toml ...
    python scripts/teacher_study.py report OUT            # every table and figure, from OUT alone

``export`` reads a finished ``soaprl reproduce`` of the configs back from RUN_DIR's results store
(nothing is recomputed: every job is already there) and writes ``OUT/runs.npz`` (compressed: each
curve's per-run executed and evaluated steps as uint16, the teacher seed of each run) and
``OUT/teaching.json`` (per teacher: the taught episodes, the learned rewards' diagnostics and the
cosines between them, so the "not testable" reasons are recomputed too), then runs ``report``.
``report`` rebuilds the results from those two files and writes ``report.md``, ``summary.json``
and the figures with the one report code `soaprl.experiments.report.write_report`: the tables a
reader checks are recomputed from the committed data, not copied.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError

#: Reward pairs whose cosine per teacher goes into teaching.json (the claims' identity test).
COSINE_PAIRS = (("reirl", "reirlp"), ("reirl-boularias", "reirlp-boularias"), ("soap", "reirlp"),
                ("soap", "reirl"), ("soap", "reirl-boularias"), ("soap", "reirlp-boularias"))


def _curve_key(cfg: Any, curve: Any) -> str:
    return f"{cfg.name}/{curve.reward}{'-reuse' if curve.reuse else ''}"


def export(run_dir: Path, out: Path, configs: list[Path]) -> None:
    """Write runs.npz and teaching.json of a finished study (module docstring)."""
    from soaprl.executors import LocalExecutor
    from soaprl.experiments.config import load_config
    from soaprl.experiments.sweep import run_sweep

    cfgs = [load_config(p) for p in configs]
    stats: dict[str, Any] = {}
    results = run_sweep(cfgs, run_dir, LocalExecutor(1), stats=stats)
    if stats.get("ran"):
        raise SoaprlError(f"{run_dir}: {stats['ran']} jobs were not done yet; run the study first")
    save(results, out, stats.get("all_job_seconds"))


def save(results: list[Any], out: Path, job_seconds: float | None = None) -> None:
    """runs.npz and teaching.json of ``results`` (`soaprl.experiments.sweep.ExperimentResult`s)."""
    from soaprl import __version__
    from soaprl.engine import ENGINE_VERSION
    from soaprl.experiments.report import reward_cosine

    arrays: dict[str, np.ndarray] = {}
    teaching: dict[str, Any] = {}
    for res in results:
        for c in res.curves:
            key = _curve_key(res.config, c.curve)
            for name, v in (("steps", c.steps), ("eval_steps", c.eval_steps)):
                if not np.array_equal(v, np.round(v)) or v.min() < 0 or v.max() > 65535:
                    raise SoaprlError(f"{key}: {name} are not whole step counts")
                arrays[f"{key}/{name}"] = v.astype(np.uint16)
            arrays[f"{key}/teachers"] = np.asarray(c.teacher_seeds, dtype=np.int32)
            arrays[f"{key}/eval_episodes"] = np.asarray(c.eval_episodes, dtype=np.int32)
        for seed, t in res.teaching.items():
            row = teaching.setdefault(res.config.name, {})
            diag = {}
            for name, d in (t.get("reward_diagnostics") or {}).items():
                diag[name] = None if d is None else {k: v for k, v in d.items() if k != "ess_per_iteration"}
            row[str(seed)] = {
                "episodes": t["episodes"], "solved": t["solved"], "seconds": t.get("seconds"),
                "session_hashes": t.get("session_hashes"), "reward_hashes": t.get("reward_hashes"),
                "reward_diagnostics": diag,
                "cosines": {**(t.get("cosines") or {}),
                            **{f"{a}|{b}": reward_cosine(t, a, b) for a, b in COSINE_PAIRS
                               if a in (t.get("rewards") or {}) and b in (t.get("rewards") or {})}},
            }
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "runs.npz", **arrays)
    meta = {"kind": "soaprl-teacher-study", "soaprl_version": __version__, "engine": ENGINE_VERSION,
            "configs": [r.config.to_dict() for r in results], "teaching": teaching,
            "job_seconds": job_seconds}
    (out / "teaching.json").write_text(json.dumps(meta, indent=1, allow_nan=False, default=float))


def load(out: Path) -> tuple[list[Any], dict[str, Any]]:
    """The `ExperimentResult`s of an exported study, from runs.npz and teaching.json alone."""
    from soaprl.experiments.config import parse_config
    from soaprl.experiments.sweep import CurveResult, ExperimentResult

    meta = json.loads((out / "teaching.json").read_text())
    results = []
    with np.load(out / "runs.npz", allow_pickle=False) as data:
        for body in meta["configs"]:
            cfg = parse_config(body, f"{out}/teaching.json: {body['name']}")
            curves = []
            for curve in cfg.curves:
                key = _curve_key(cfg, curve)
                steps = data[f"{key}/steps"].astype(float)
                empty = np.zeros((steps.shape[0], 0))
                curves.append(CurveResult(
                    curve=curve, steps=steps, returns=empty, env_returns=empty,
                    eval_episodes=data[f"{key}/eval_episodes"].astype(int),
                    eval_steps=data[f"{key}/eval_steps"].astype(float), eval_env_returns=empty,
                    teacher_seeds=tuple(int(s) for s in data[f"{key}/teachers"]),
                ))
            teaching = {int(s): t for s, t in meta["teaching"][cfg.name].items()}
            results.append(ExperimentResult(config=cfg, curves=tuple(curves), teaching=teaching))
    return results, meta


def report(out: Path, title: str) -> dict[str, Any]:
    """Recompute report.md, summary.json and the figures of an exported study into ``out``."""
    import time

    from soaprl.experiments.report import write_report

    t0 = time.time()
    results, meta = load(out)
    jobs = meta.get("job_seconds")
    backend = ("recomputed from runs.npz + teaching.json" if jobs is None else
               f"recomputed from runs.npz + teaching.json; the study's jobs took {jobs:.0f} s, summed "
               "over workers")
    return write_report(results, out, title=title, seconds=time.time() - t0, backend=backend)


def main(argv: list[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    ex = sub.add_parser("export", help="write runs.npz + teaching.json of a finished study, then report")
    ex.add_argument("run_dir", type=Path)
    ex.add_argument("out", type=Path)
    ex.add_argument("--config", type=Path, action="append", required=True)
    ex.add_argument("--title", default="cartpole: the teacher as the unit")
    rp = sub.add_parser("report", help="recompute every table and figure from OUT's committed data")
    rp.add_argument("out", type=Path)
    rp.add_argument("--title", default="cartpole: the teacher as the unit")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "export":
            export(args.run_dir, args.out, args.config)
        summary = report(args.out, args.title)
    except (SoaprlError, OSError, KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    paper = summary["teacher_level"]["paper_claims"]
    print(f"{args.out}/report.md: {len(paper)} paper claims; executed holds "
          f"{sum(r['executed'] == 'holds' for r in paper)}, evaluated holds "
          f"{sum(r['evaluated'] == 'holds' for r in paper)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
