"""`soaprl demo`: the main job, run by `make demo` on the embedded defaults."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import typer

from soaprl.cli import app, emit, err_console


def teach_paper_protocol(out: Path, seed: int, teacher: str = "noisy") -> dict:
    """The paper's two chained SOAP runs on the cart-pole; returns paths and episode counts."""
    from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
    from soaprl.teaching import TeachConfig, teach

    out.mkdir(parents=True, exist_ok=True)
    result: dict = {"seed": seed, "teacher": teacher}
    reward = None
    for run, s0 in enumerate(PAPER_INIT_STATES, start=1):
        session = out / f"cartpole-{teacher}-seed{seed}-run{run}.db"
        session.unlink(missing_ok=True)
        cfg = TeachConfig(teacher=teacher, seed=seed, max_episodes=60 if run == 2 else 40,
                          env_options={"init_state": s0})

        def progress(ep, w, run=run) -> None:  # noqa: ANN001
            err_console.print(f"  run {run} episode {ep.index:2d}: {ep.length:4d} steps balanced")

        r = teach(cfg, session, init_reward=reward, on_episode=progress)
        reward = r.reward
        reward_path = reward.save(session.with_suffix(".reward.json"))
        eps = r.session.episodes
        result[f"run{run}"] = {
            "session": str(session),
            "reward": str(reward_path),
            "episodes": len(eps),
            "solved": eps[-1].length == 5000,
            "corrections": int(sum(e.n_corrections for e in eps)),
        }
    return result


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="The demo's directory (replaced on each run)."),
    seed: int = typer.Option(0, help="Teacher seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Teach the cart-pole with a simulated teacher (two SOAP runs) and report the files."""
    t0 = time.time()
    if out.exists():
        shutil.rmtree(out)
    err_console.print(f"[1/3] teaching the cart-pole with the noisy simulated teacher (seed {seed})")
    summary = teach_paper_protocol(out / "teaching", seed)
    err_console.print("[2/3] the paper's cart-pole experiments, quick variant (Figs. 2, 3a, 3b, 4a, 4b)")
    from soaprl.cli.reproduce import reproduce_cartpole, reproduce_configs

    cart = reproduce_cartpole(reproduce_configs("cartpole", True, [], []), out / "reproduce-cartpole",
                              "local", None, None)
    summary["cartpole_reproduction"] = {k: cart[k] for k in ("report", "claims", "claims_reproduced",
                                                              "seconds")}
    err_console.print("[3/3] the visual-servoing experiment, quick variant (Figs. 6, 7)")
    vs_line = _visual_servo(out / "reproduce-visual-servo", summary)
    summary["seconds"] = round(time.time() - t0, 1)
    r1, r2 = summary["run1"], summary["run2"]
    human = (
        f"run 1 from s0=[0,0,0,0.01]: {r1['episodes']} episodes, "
        f"{'balanced 5000 steps' if r1['solved'] else 'not solved'}\n"
        f"run 2 from s0=[0,0,0,-0.6] (w chained): {r2['episodes']} episodes, "
        f"{'balanced 5000 steps' if r2['solved'] else 'not solved'}\n"
        f"sessions: {r1['session']}, {r2['session']}\n"
        f"SOAP reward (both runs): {r2['reward']}\n"
        f"inspect with: soaprl inspect {r2['session']}\n"
        f"cart-pole quick reproduction: {cart['claims_reproduced']} of {cart['claims']} claims "
        f"reproduced; figures and report in {cart['out']} ({cart['report']})\n"
        f"{vs_line}\n"
        f"total {summary['seconds']:.0f} s; the full paper-scale run: soaprl reproduce cartpole"
    )
    emit(summary, as_json, human)


def _visual_servo(out: Path, summary: dict) -> str:
    try:
        from soaprl.tasks.visual_servo.experiment import reproduce_visual_servo
    except ImportError:
        return "visual-servo reproduction: not available in this build"
    vs = reproduce_visual_servo(out, quick=True, backend="local", address=None, workers=None, figures=[])
    summary["visual_servo_reproduction"] = {k: vs.get(k) for k in ("report", "claims", "claims_reproduced",
                                                                    "seconds")}
    return (f"visual-servo quick reproduction: {vs['claims_reproduced']} of {vs['claims']} claims "
            f"reproduced; figures and report in {out}")
