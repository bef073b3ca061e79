"""`soaprl tasks`: the registered tasks, where each comes from, its scenarios and studies."""

from __future__ import annotations

import typer

from soaprl.cli import app, emit


def describe_task(name: str) -> dict:
    """What a user needs to know to teach, train and reproduce a task."""
    from soaprl.experiments.config import builtin_config_names
    from soaprl.task import get_task

    task = get_task(name)
    return {
        "name": task.name,
        "source": task.source,
        "action_dim": task.action_dim,
        "dt": task.dt,
        "policy_features": task.policy_features().n_features,
        "reward_features": task.reward_features().n_features,
        "scenarios": {s.name: s.description for s in task.scenarios.values()},
        "compiled_rollout": task.make_rollout is not None,
        "reference_reward": None if task.reference_reward is None else task.reference_reward.description,
        "studies": list(builtin_config_names(name)),
    }


@app.command("tasks")
def tasks(
    task: str = typer.Argument(None, metavar="[TASK]", help="Describe one task (a name or a task file)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """List the registered tasks (built-in, installed plugins) or describe one."""
    from soaprl.task import task_names

    names = [task] if task else list(task_names())
    described = [describe_task(n) for n in names]
    lines = []
    for d in described:
        lines.append(f"{d['name']} ({d['source']}): {d['action_dim']} action dims, {d['policy_features']} "
                     f"policy / {d['reward_features']} reward features, "
                     f"{'compiled' if d['compiled_rollout'] else 'generic gymnasium'} rollout")
        for s, text in d["scenarios"].items():
            lines.append(f"  scenario {s}: {text}")
        if d["studies"]:
            lines.append(f"  studies: {', '.join(d['studies'])}")
    emit({"tasks": described}, as_json, "\n".join(lines))
