"""Every stored RL run's two learning curves, out of a results store, as one CSV table.

``soaprl export RESULTS.db --format csv --out curves.csv`` writes one row per episode of each
run's executed curve (``curve = executed``: the exploration rollouts) and per evaluation of its
mean policy (``curve = eval``), with the run's task, scenario, reward, method, engine, whether
it started from a taught policy, its root seed and index. The file is read without changing a
byte (read-only), and every row's checksum is checked. Text cells that begin with ``=``, ``+``,
``-`` or ``@`` get a leading quote, so a spreadsheet does not run them as formulas.
"""

from __future__ import annotations

import csv
import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError
from soaprl.store.results import SCHEMA_VERSION, _checksum, _inspect_existing
from soaprl.store.sqlite import connect_readonly

#: The CSV's columns, in order.
COLUMNS = ("run_key", "task", "scenario", "reward", "method", "engine", "reused_policy", "seed",
           "run", "curve", "episode", "steps", "return", "env_return")


def _text(value: Any) -> str:
    text = "" if value is None else str(value)
    return "'" + text if text[:1] in ("=", "+", "-", "@") else text


def curve_rows(path: str | Path) -> Iterator[dict[str, Any]]:
    """The rows of the CSV (see the module docstring), run by run in the store's order."""
    path = Path(path)
    _inspect_existing(path)
    if not path.is_file() or path.stat().st_size == 0:
        raise SoaprlError(f"{path}: no such results file")
    try:
        conn = connect_readonly(path)
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        if str(meta.get("schema_version")) != str(SCHEMA_VERSION):
            raise SoaprlError(f"{path}: results schema {meta.get('schema_version')}, this soaprl "
                              f"reads {SCHEMA_VERSION}")
        rows = conn.execute("SELECT key, payload, result, checksum FROM jobs WHERE kind = 'train' "
                            "ORDER BY finished_at, key").fetchall()
    except (sqlite3.Error, UnicodeDecodeError) as exc:
        raise SoaprlError(f"{path}: unreadable results file ({exc})") from None
    finally:
        if "conn" in locals():
            conn.close()
    for key, payload, result, checksum in rows:
        if _checksum(key, payload, result) != checksum:
            raise SoaprlError(f"{path}: the stored row of job {str(key)[:12]} is corrupt (checksum)")
        p, r = json.loads(payload), json.loads(result)
        c = p["config"]
        head = {"run_key": r["key"], "task": _text(c.get("task")), "scenario": _text(c.get("scenario")),
                "reward": _text(c.get("reward_name")), "method": _text(c.get("method")),
                "engine": _text(c.get("engine", "linear")),
                "reused_policy": c.get("init_theta") is not None, "seed": c.get("seed"),
                "run": r["run"]}
        for i, (steps, ret, env) in enumerate(zip(r["steps"], r["returns"], r["env_returns"],
                                                   strict=True)):
            yield {**head, "curve": "executed", "episode": i, "steps": steps, "return": ret,
                   "env_return": env}
        for ep, steps, ret, env in zip(r["eval_episodes"], r["eval_steps"], r["eval_returns"],
                                       r["eval_env_returns"], strict=True):
            yield {**head, "curve": "eval", "episode": ep, "steps": steps, "return": ret,
                   "env_return": env}


def write_curves_csv(path: str | Path, out: str | Path) -> int:
    """Write `curve_rows` of the results store ``path`` to ``out``; the number of rows."""
    out = Path(out)
    tmp = out.with_name(f".{out.name}.part")
    n = 0
    try:
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=COLUMNS)
            writer.writeheader()
            for row in curve_rows(path):
                writer.writerow(row)
                n += 1
        tmp.replace(out)  # a complete file or none
    finally:
        tmp.unlink(missing_ok=True)
    return n
