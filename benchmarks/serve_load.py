"""Load on the study server: N simulated participants teaching the cart-pole at 50 Hz.

Starts ``soaprl serve`` (SQLite, or PostgreSQL with ``--db``), runs N simulated participants
(the ``noisy`` teacher) over loopback in this process for ``--seconds`` each, and prints per
N: the share of frames on time (at most 1.5 periods, 30 ms, after the frame before), the
key round trip (a key event sent -> the server's acknowledgement) p50 / p99, and
the server's CPU (share of one core); and, as the server counts them, the share of frames it
sent within half a period of their schedule and the committed episodes it flagged
``below_pace`` (shown at under 90% of their intended frame rate). The largest N with >= 95% of frames on time
(received, the stricter of the two) is the capacity. The clients share the machine with the
server (``--client-procs`` spreads them over processes), so the numbers are a lower bound.

    python benchmarks/serve_load.py --n 5,10,20,30 --seconds 8
    python benchmarks/serve_load.py --db postgresql://user@127.0.0.1:5432/study
    python benchmarks/serve_load.py --temp-postgres     # a throwaway local PostgreSQL
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
import urllib.request
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from soaprl.server.client import SimulatedParticipant  # noqa: E402
from tests.server.conftest import ADMIN, Server, write_study  # noqa: E402


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _run(clients: list[SimulatedParticipant], frames: int) -> None:
    await asyncio.gather(*(c.teach(stop_after_frames=frames) for c in clients))


def _client_process(url: str, tokens: list[str], seeds: list[int], frames: int) -> list[dict]:
    """Run some of the participants in a process of their own; their stats."""
    clients = [SimulatedParticipant(url, t, teacher="noisy", seed=s) for t, s in zip(tokens, seeds,
                                                                                       strict=True)]
    asyncio.run(_run(clients, frames))
    return [{"frames": c.stats.frames, "late": c.stats.late, "rtt": c.stats.round_trips_ms}
            for c in clients]


def measure(n: int, seconds: float, db: str | None, procs: int = 1) -> dict[str, float]:
    """One load level: n participants for ``seconds``, run by ``procs`` client processes."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        study = write_study(folder, participants=n, episodes=1000, speed=1.0)
        if db:  # a fresh store per level: one study name per database
            import psycopg

            with psycopg.connect(db, autocommit=True) as conn:
                for table in ("meta", "participants", "answers", "progress", "session_files",
                              "declined", "recruitment"):
                    conn.execute(f"DROP TABLE IF EXISTS {table}")
        server = Server(study, folder / "root", db).start()
        try:
            tokens = server.tokens()
            for t in tokens:
                SimulatedParticipant(server.url, t).consent()
            cpu0, t0 = _cpu_seconds(server.proc.pid), time.perf_counter()
            groups = [list(range(i, n, procs)) for i in range(procs)]
            with ProcessPoolExecutor(procs) as pool:
                parts = pool.map(_client_process, [server.url] * procs,
                                 [[tokens[i] for i in g] for g in groups], groups,
                                 [int(seconds * 50)] * procs)
                stats = [st for part in parts for st in part]
            cpu = (_cpu_seconds(server.proc.pid) - cpu0) / (time.perf_counter() - t0)
            req = urllib.request.Request(server.url + "/admin/api/progress",
                                         headers={"authorization": f"Bearer {ADMIN}"})
            progress = json.loads(urllib.request.urlopen(req).read())
            sent = progress["frames"]
            # Committed episodes, and those the server could not show at 90% of their pace.
            done = [t for row in progress["participants"] for t in row["progress"].values()]
            committed = sum(t["episodes"] for t in done)
            slow = sum(len(t.get("below_pace", [])) for t in done)
        finally:
            server.stop()
    frames = sum(st["frames"] for st in stats)
    late = sum(st["late"] for st in stats)
    rtt = np.array([r for st in stats for r in st["rtt"]])
    return {"n": n, "frames": frames, "on_time": 1 - late / max(frames, 1),
            "sent_on_time": 1 - sent["late"] / max(sent["frames"], 1),
            "rtt_p50": float(np.percentile(rtt, 50)) if rtt.size else float("nan"),
            "rtt_p99": float(np.percentile(rtt, 99)) if rtt.size else float("nan"),
            "cpu": cpu, "episodes": committed, "below_pace": slow}


def main() -> None:
    """Measure every load level and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="5,10,20,30", help="participant counts, comma-separated")
    ap.add_argument("--seconds", type=float, default=8.0, help="teaching time per participant")
    ap.add_argument("--db", default=None, help="postgresql://... (default: SQLite)")
    ap.add_argument("--client-procs", type=int, default=1,
                    help="processes the simulated participants are spread over")
    ap.add_argument("--temp-postgres", action="store_true",
                    help="start a throwaway PostgreSQL (initdb + pg_ctl) and use it")
    args = ap.parse_args()
    if args.temp_postgres:
        from tests.server.conftest import temp_postgres

        with temp_postgres() as url:
            args.db = url
            run_levels(args)
    else:
        run_levels(args)


def run_levels(args: argparse.Namespace) -> None:
    """Print the table for every load level of ``args``."""
    store = "PostgreSQL" if args.db else "SQLite"
    print(f"store {store}, {os.cpu_count()} cores, {args.seconds:g} s per level, 50 Hz frames, "
          f"{args.client_procs} client process(es)")
    print(f"{'N':>4} {'frames':>7} {'sent on time':>12} {'received on time':>16} {'rtt p50':>8} "
          f"{'rtt p99':>8} {'server CPU':>10} {'episodes below pace':>20}")
    best = 0
    for n in (int(v) for v in args.n.split(",")):
        r = measure(n, args.seconds, args.db, args.client_procs)
        print(f"{n:>4} {r['frames']:>7} {r['sent_on_time']:>12.1%} {r['on_time']:>16.1%} "
              f"{r['rtt_p50']:>6.1f}ms "
              f"{r['rtt_p99']:>6.1f}ms {r['cpu']:>9.0%} "
              f"{r['below_pace']:>11} of {r['episodes']:<5}", flush=True)
        if r["on_time"] >= 0.95:
            best = n
    print(f"largest N with >= 95% frames on time: {best}")


if __name__ == "__main__":
    main()
