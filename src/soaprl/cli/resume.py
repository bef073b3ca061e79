"""``teach --resume``: options given on the command line against the session's own.

A resumed session goes on exactly as it was taught; an option that would change that
(another teacher, seed, start state, env, COACH setting, or a start reward or policy) is
refused in one line naming each, instead of being silently ignored. ``--max-episodes`` may
change: the new budget is applied and recorded in the session.
"""

from __future__ import annotations

from typing import Any

from soaprl.errors import SoaprlError

#: Options that only start a session: a resumed one has its start already.
START_ONLY = ("init_reward", "init_policy")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return float(a) == float(b)
    return a == b


def _show(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(_show(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def resume_conflicts(recorded: dict[str, Any], given: dict[str, Any]) -> list[str]:
    """The given options (``--name value``) that contradict the recorded TeachConfig dict.

    ``given`` maps option names as TeachConfig spells them (``teacher``, ``seed``,
    ``criterion``, ``coach``, ``env_options``, and the start-only ``init_reward`` /
    ``init_policy``) to the values the user typed; only explicitly given options belong there.
    """
    out = []
    for name, value in given.items():
        flag = "--" + name.replace("_", "-")
        if name in START_ONLY:
            out.append(f"{flag} (it only starts a session)")
        elif name == "env_options":
            have = recorded.get("env_options") or {}
            for key, v in value.items():
                if not _same(have.get(key), v):
                    shown = f"--init-state {_show(v)}" if key == "init_state" else f"--env {key}={_show(v)}"
                    was = "the task's default" if key not in have else _show(have[key])
                    out.append(f"{shown} (the session has {was})")
        elif name == "coach":
            had = recorded.get("coach")
            if isinstance(had, dict):  # as read back now (a session from before step rules: plain)
                from soaprl.coach import CoachConfig

                had = CoachConfig.from_dict(had).to_dict()
            if value != had:
                out.append("--credit-assignment, --step-rule, --error-magnitude, --coach-beta "
                           "(the session's COACH settings differ)")
        elif not _same(recorded.get(name), value):
            had = recorded.get(name)
            was = "the default" if had is None else _show(had)  # None: the option was not given
            out.append(f"{flag} {_show(value)} (the session has {was})")
    return out


def check_resume(path: object, recorded: dict[str, Any], given: dict[str, Any]) -> None:
    """Refuse, in one line, options that contradict the session being resumed."""
    conflicts = resume_conflicts(recorded, given)
    if conflicts:
        raise SoaprlError(f"{path}: {'; '.join(conflicts)} contradict the session; leave them out "
                          "to continue it as it was taught (only --max-episodes may change)")
