"""``--env KEY=VALUE`` options checked against the task's env before anything is written.

The names an env takes are read from its constructor's signature (and, where it passes
``**overrides`` on to a parameters dataclass, that dataclass's fields), so a wrong name is
answered with the valid ones; an option annotated ``int`` must be a whole number; a start
state from which the episode ends at the first step is refused (nothing could be taught).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError

#: Constructor arguments that are not env options a user sets with --env.
_NOT_OPTIONS = {"self", "render_mode", "params"}


def _target(make_env: Any) -> Any:
    return make_env.__init__ if inspect.isclass(make_env) else make_env


def _hints(fn: Any) -> dict[str, Any]:
    try:
        return typing.get_type_hints(fn)
    except Exception:  # an annotation that does not resolve: go on without types
        return {}


def _dataclass_in(hint: Any) -> type | None:
    for candidate in (hint, *typing.get_args(hint)):
        if inspect.isclass(candidate) and dataclasses.is_dataclass(candidate):
            return candidate
    return None


def env_option_types(make_env: Any) -> tuple[dict[str, Any], bool]:
    """Option name -> annotation of what ``make_env`` takes, and whether that list is complete.

    A factory that only forwards ``**options`` is followed to the class it returns; the
    fields of a parameters dataclass are options when the constructor takes ``**overrides``.
    """
    fn = _target(make_env)
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return {}, False
    params = [p for p in sig.parameters.values() if p.name != "self"]
    hints = _hints(fn)
    if all(p.kind is p.VAR_KEYWORD for p in params) and inspect.isclass(hints.get("return")):
        return env_option_types(hints["return"])
    names: dict[str, Any] = {}
    complete = True
    dataclass_fields: dict[str, Any] = {}
    for p in params:
        if p.kind is p.VAR_KEYWORD:
            complete = False
            continue
        if p.kind is p.VAR_POSITIONAL:
            continue
        found = _dataclass_in(hints.get(p.name))
        if found is not None:
            dataclass_fields = {f.name: _hints(found).get(f.name, f.type) for f in dataclasses.fields(found)}
        if p.name in _NOT_OPTIONS:
            continue
        names[p.name] = hints.get(p.name, Any)
    if dataclass_fields and not complete:
        names.update(dataclass_fields)
        complete = True  # the **overrides are the dataclass's fields
    return names, complete


def _whole(key: str, value: float) -> int:
    if not float(value).is_integer():
        raise SoaprlError(f"--env {key} must be a whole number, got {value:g}")
    return int(value)


def _is_int(hint: Any) -> bool:
    if hint is int:
        return True
    args = typing.get_args(hint)
    return typing.get_origin(hint) in (typing.Union, types.UnionType) and int in args and float not in args


def _int_items(hint: Any) -> bool:
    for h in (hint, *typing.get_args(hint)):
        args = typing.get_args(h)
        if typing.get_origin(h) is not None and args and all(a is int or a is Ellipsis for a in args):
            return True
    return False


def check_env_options(task: Any, options: dict[str, object]) -> dict[str, object]:
    """The options with whole numbers where the env takes ints; a wrong name or value is a
    one-line error listing what the env takes. The env is built once to check the values."""
    from soaprl.limits import MAX_STEPS, check_int

    types, complete = env_option_types(task.make_env)
    out: dict[str, object] = {}
    for key, value in options.items():
        # Options soaprl itself reads, whatever the env's constructor says about them.
        if key in ("seed", "max_steps"):
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise SoaprlError(f"--env {key} takes one whole number, got {value!r}")
            whole = _whole(key, value)
            check_int(whole, f"--env {key}", low=0 if key == "seed" else 1,
                      high=2**32 - 1 if key == "seed" else MAX_STEPS)
            out[key] = whole
            continue
        hint = types.get(key)
        if hint is None and complete:
            raise SoaprlError(f"unknown --env option {key!r} for {task.name}; choose from "
                              f"{', '.join(sorted(types))}")
        if hint is not None and _is_int(hint) and isinstance(value, float):
            value = _whole(key, value)
        elif hint is not None and _int_items(hint) and isinstance(value, list | tuple):
            value = [_whole(key, v) for v in value]
        out[key] = value
    try:
        task.make_env(**{**task.default_env_options, **out})
    except TypeError as exc:
        found = re.search(r"unexpected keyword argument '([^']+)'", str(exc))
        if found:
            known = f"; choose from {', '.join(sorted(types))}" if types else ""
            raise SoaprlError(f"unknown --env option {found.group(1)!r} for {task.name}{known}") from None
        raise SoaprlError(f"bad --env option for {task.name}: {exc}") from None
    except SoaprlError:
        raise
    except Exception as exc:  # whatever the env's constructor raises for a bad value
        raise SoaprlError(f"bad --env option for {task.name}: {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())[:300]}") from None
    return out


def check_start(task: Any, options: dict[str, object]) -> None:
    """Refuse env options whose episodes end at the first step (a start state past the
    task's failure bounds): such a session would teach nothing."""
    env = task.make_env(**{**task.default_env_options, **options})
    try:
        obs, _ = env.reset()
        obs = np.asarray(obs, dtype=np.float64)
        if not np.all(np.isfinite(obs)):
            raise SoaprlError(f"the start state of {task.name} is not finite: {obs.tolist()}")
        action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
        _, _, terminated, _, _ = env.step(action)
    finally:
        env.close()
    if terminated:
        where = options.get("init_state")
        shown = f" {','.join(f'{v:g}' for v in where)}" if isinstance(where, list | tuple) else ""
        raise SoaprlError(f"the start state{shown} of {task.name} ends the episode at the first step "
                          "(outside the task's failure bounds); nothing could be taught from it")

