"""`soaprl demo`: the main job, run by `make demo` on the embedded defaults."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import typer

from soaprl.cli import app, emit, err_console, interrupt
from soaprl.errors import SoaprlError

#: The file that marks a folder as the demo's own (the only kind it will clear).
MARKER = ".soaprl-demo"
#: The task and built-in config whose teaching stage the demo teaches.
DEMO_TASK = "cartpole"
DEMO_CONFIG = "cartpole-fig2"


def prepare_out(out: Path) -> None:
    """Create ``out``, or clear it if an earlier demo made it; refuse anything else."""
    from soaprl.paths import check_output_folder

    check_output_folder(out, "the demo's folder")  # no link, no device, writable
    if out.exists() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise SoaprlError(f"{out}: is not empty and was not made by soaprl demo; "
                              "choose another --out (the demo clears only its own folder)")
    try:
        if out.exists() and any(out.iterdir()):
            shutil.rmtree(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / MARKER).write_text("made by soaprl demo; `soaprl demo` may clear this folder\n")
    except OSError as exc:
        raise SoaprlError(f"cannot write the demo into {out}: {exc.strerror}") from None


def teach_paper_protocol(out: Path, seed: int, teacher: str = "noisy") -> dict:
    """The paper's two chained SOAP runs (the built-in Fig. 2 config's teaching stage)."""
    from soaprl.experiments.config import builtin_config
    from soaprl.task import get_task
    from soaprl.teaching import TeachConfig, teach

    task = get_task(DEMO_TASK)
    runs = builtin_config(DEMO_CONFIG, DEMO_TASK).teaching.runs(seed)
    out.mkdir(parents=True, exist_ok=True)
    result: dict = {"seed": seed, "teacher": teacher}
    reward = None
    for k, run in enumerate(runs, start=1):
        session = out / f"{task.name}-{teacher}-seed{seed}-run{k}.db"
        cfg = TeachConfig(task=task.name, teacher=teacher, seed=run["seed"],
                          max_episodes=run["max_episodes"], env_options=run["env_options"])

        def progress(ep: Any, w: Any, k: int = k) -> None:
            err_console.print(f"  run {k} episode {ep.index:2d}: {ep.length:4d} steps")

        r = teach(cfg, session, init_reward=reward, on_episode=progress)
        reward = r.reward
        reward_path = reward.save(session.with_suffix(".reward.json"))
        eps = r.session.episodes
        result[f"run{k}"] = {
            "session": str(session),
            "reward": str(reward_path),
            "init_state": list(run["env_options"].get("init_state", ())),
            "episodes": len(eps),
            "solved": bool(r.solved),
            "corrections": int(sum(e.n_corrections for e in eps)),
        }
    return result


def _quick_study(task: str, out: Path, summary: dict, label: str) -> str:
    from soaprl.cli.progress import ConsoleProgress
    from soaprl.cli.reproduce import reproduce_configs, reproduce_sweep

    configs = reproduce_configs(task, True, [], [])
    if not configs:
        raise SoaprlError(f"task {task} has no quick study to run")
    res = reproduce_sweep(configs, out, "local", None, None, ConsoleProgress(), quick=True)
    summary[label] = {k: res.get(k) for k in ("report", "claims", "claims_reproduced", "seconds")}
    return (f"{task} quick reproduction: {res['claims_reproduced']} of {res['claims']} claims "
            f"reproduced; figures and report in {out}")


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), metavar="DIR",
                             help="The demo's folder (cleared on each run if the demo made it)."),
    seed: int = typer.Option(0, min=0, metavar="N", help="Teacher seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Teach the cart-pole with a simulated teacher, then the quick studies of both paper tasks."""
    t0 = time.time()
    prepare_out(out)
    interrupt.set_note(lambda: f"the demo in {out} is incomplete; run soaprl demo again "
                               "(it starts over in its own folder)")
    err_console.print(f"[1/3] teaching the cart-pole with the noisy simulated teacher (seed {seed})")
    summary = teach_paper_protocol(out / "teaching", seed)
    err_console.print("[2/3] the paper's cart-pole experiments, quick variant (Figs. 2, 3a, 3b, 4a, 4b)")
    cart_line = _quick_study("cartpole", out / "reproduce-cartpole", summary, "cartpole_reproduction")
    err_console.print("[3/3] the visual-servoing experiment, quick variant (Figs. 6, 7)")
    vs_line = _quick_study("visual-servo", out / "reproduce-visual-servo", summary,
                           "visual_servo_reproduction")
    summary["seconds"] = round(time.time() - t0, 1)
    lines = []
    for k in (1, 2):
        r = summary[f"run{k}"]
        lines.append(f"run {k} from s0={r['init_state']}: {r['episodes']} episodes, "
                     f"{'solved (green light)' if r['solved'] else 'not solved'}")
    r2 = summary["run2"]
    human = "\n".join([
        *lines,
        f"sessions: {summary['run1']['session']}, {r2['session']}",
        f"SOAP reward (both runs): {r2['reward']}",
        f"inspect with: soaprl inspect {r2['session']}",
        cart_line, vs_line,
        f"total {summary['seconds']:.0f} s; the full paper-scale run: soaprl reproduce cartpole",
    ])
    emit(summary, as_json, human)
