"""A [`Task`][soaprl.task.Task] over any gymnasium env with a continuous Box action space.

[`gym_task`][soaprl.gym_task.gym_task] builds the task from keyword arguments; a TOML task file
(`soaprl.taskfile`) is parsed into exactly these arguments, so a task written in Python
and one written in a file are the same thing::

    from soaprl import gym_task, register_task

    register_task("my-pendulum", lambda: gym_task(
        "my-pendulum", "Pendulum-v1",
        controller=my_controller,                  # state -> action in the env's units
        policy_features={"dims": [0, 1, 2], "lows": [-1, -1, -8], "highs": [1, 1, 8],
                         "counts": [5, 5, 7]},
        success_return=-200.0,
    ))

What soaprl does with the env (`GymTaskEnv`, the env every soaprl part steps):

- **actions**: the policy acts in [-1, 1] per dimension; ``a_env = mid + half * a`` maps it onto
  the Box bounds. The reference controller answers in the env's units and is mapped back
  into the same normalized units before a correction compares the two.
- **state**: what the policy, the teacher and the reward see is the observation, or
  ``state(env, obs)`` when given (e.g. an angle from its cosine and sine).
- **start**: every reset uses the same seed (``reset_seed``), so episodes start alike, as the
  paper's fixed initial conditions do; with ``start_state`` the hook
  ``start_hook(env, start_state) -> observation`` then puts the env there, for envs whose
  reset cannot take a state.
- **step cap** ``max_steps`` and **dt** default to the env's (``env.spec.max_episode_steps``,
  ``env.unwrapped.dt``).

Bad arguments raise a one-line [`SoaprlError`][soaprl.errors.SoaprlError] naming the argument (the
task file's key of the same name). The env is built once here to check the spaces, the
state and the controller, so mistakes show before anything is recorded.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import importlib.util
import math
import os
import re
import sys
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.limits import MAX_FEATURES, MAX_STEPS, check_int
from soaprl.objectives.learners import RECOMMENDED_SOAP
from soaprl.rl.search import POWER_KEYS
from soaprl.task import ReferenceReward, Scenario, Task, outcome_templates
from soaprl.teachers.base import ReferenceTeacher, TeacherNoise
from soaprl.trajectory import Episode

StateFn = Callable[[gym.Env, np.ndarray], np.ndarray]
"""``state(env, obs) -> state``: what the policy, teacher and reward see."""
StartHook = Callable[[gym.Env, np.ndarray], np.ndarray]
"""``start_hook(env, start_state) -> observation``: put a freshly reset env into a state."""
Controller = Callable[[np.ndarray], np.ndarray]
"""``controller(state) -> action`` in the env's units: the simulated teacher's reference."""

#: Env options (of `Task.make_env`, scenarios and ``--env``) that soaprl itself reads;
#: every other option is a keyword argument of ``gymnasium.make`` (or of the env factory).
RESERVED_OPTIONS = ("init_state", "seed", "max_steps", "render_mode")
DIRECTIONS = ("left", "right", "up", "down")
#: gymnasium's own "module:EnvName-v0" form (import the module, then make the id) is an id.
_ENV_ID = re.compile(r":[\w./-]+-v\d+$")
FEATURE_KEYS = ("dims", "lows", "highs", "counts", "periodic", "width_scale", "normalized", "names",
                "additive", "action_counts")


# --- "module:attribute" references ---------------------------------------------------------------


def resolve(ref: Any, key: str, folder: Path | None = None) -> Any:
    """The object a ``"module:attribute"`` string names (anything else is returned as is).

    With ``folder`` (a task file's directory), a module found there (``folder/module.py`` or a
    package ``folder/module/``) is imported from it, under a name private to that folder, so
    two task files may each have a ``controller.py``; other modules are imported normally.
    """
    if not isinstance(ref, str):
        return ref
    module_name, sep, attr = ref.partition(":")
    if not sep or not module_name or not attr:
        raise SoaprlError(f"{key}: expected 'module:attribute', got {ref!r}")
    cwd = _cwd()
    try:
        module = _import(module_name, folder)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # whatever the user's module raises while importing
        raise SoaprlError(f"{key}: {ref!r} cannot be imported: {type(exc).__name__}: "
                          f"{_one_line(exc)}") from None
    finally:
        _keep_cwd(cwd)
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise SoaprlError(f"{key}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _import(module_name: str, folder: Path | None) -> types.ModuleType:
    top = module_name.split(".")[0]
    if folder is not None and ((folder / f"{top}.py").is_file() or (folder / top).is_dir()):
        parent = _folder_package(folder)
        # The folder on sys.path while importing lets the module import its siblings by name.
        sys.path.insert(0, str(folder))
        try:
            return importlib.import_module(f"{parent}.{module_name}")
        finally:
            sys.path.remove(str(folder))
    return importlib.import_module(module_name)


def _folder_package(folder: Path) -> str:
    """A synthetic package whose ``__path__`` is ``folder`` (its modules get unique names)."""
    folder = folder.resolve()
    name = "_soaprl_taskdir_" + hashlib.sha256(str(folder).encode()).hexdigest()[:12]
    if name not in sys.modules:
        package = types.ModuleType(name)
        package.__path__ = [str(folder)]  # type: ignore[attr-defined]
        package.__doc__ = f"modules of the task folder {folder}"
        sys.modules[name] = package
    return name


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:300]


def _callable(value: Any, key: str, folder: Path | None) -> Callable[..., Any] | None:
    if value is None:
        return None
    obj = resolve(value, key, folder)
    if not callable(obj):
        raise SoaprlError(f"{key}: {value!r} is not callable")
    return obj


# --- the env soaprl steps ---------------------------------------------------------------------


@dataclass(frozen=True)
class EnvBinding:
    """How soaprl drives one gymnasium env: its state, its start, its action scaling."""

    action_low: np.ndarray
    """Lower bounds of the env's actions (the policy's -1)."""
    action_high: np.ndarray
    """Upper bounds of the env's actions (the policy's +1)."""
    state_size: int
    """Length of the state vector."""
    state: StateFn | None = None
    """``state(env, obs)``; None: the observation is the state."""
    start_hook: StartHook | None = None
    """``start_hook(env, start_state) -> obs``, for a fixed start state."""
    failure: Callable[[Episode], bool] | None = None
    """The failure test of RL restarts; None: the env terminated the episode."""

    @property
    def mid(self) -> np.ndarray:
        """Centre of the action box (the policy's 0)."""
        return 0.5 * (self.action_high + self.action_low)

    @property
    def half(self) -> np.ndarray:
        """Half-width of the action box."""
        return 0.5 * (self.action_high - self.action_low)

    def to_env(self, action: np.ndarray) -> np.ndarray:
        """A normalized action in [-1, 1] in the env's units."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        return self.mid + self.half * a

    def to_normalized(self, action: np.ndarray) -> np.ndarray:
        """An action in the env's units in the policy's [-1, 1] units (clipped)."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        return np.clip((a - self.mid) / self.half, -1.0, 1.0)

    def state_of(self, env: gym.Env, obs: Any) -> np.ndarray:
        """The state for an observation, as a float64 vector of `state_size`."""
        raw = obs if self.state is None else self.state(env, obs)
        what = "state" if self.state is not None else "the env's observation"
        state = _numbers(raw, what)
        if state.shape[0] != self.state_size:
            raise SoaprlError(f"{what}: expected {self.state_size} entries, got shape "
                              f"{np.shape(raw)}")
        if not np.all(np.isfinite(state)):
            raise SoaprlError(f"{what}: not finite: {state.tolist()}")
        return state

    def start(self, env: gym.Env, init_state: np.ndarray | None, obs: Any) -> Any:
        """The observation after putting a freshly reset env into ``init_state`` (if any)."""
        if init_state is None:
            return obs
        if self.start_hook is None:
            raise SoaprlError("start_state: a fixed start state needs a start_hook "
                              "(module:function(env, state) -> observation)")
        out = self.start_hook(env, np.array(init_state, dtype=np.float64))
        if out is None:
            raise SoaprlError("start_hook: must return the observation of the state it set")
        return out


class GymTaskEnv(gym.Wrapper):
    """The env soaprl steps: normalized actions, the task's state, seeded fixed starts.

    Observations are the task's state (float64); ``reset()`` without a seed uses the task's
    fixed ``reset_seed``, so every episode starts the same way.
    """

    #: The task's name, so a learned reward of another task is refused (LearnedReward).
    soaprl_task: str | None = None

    def __init__(
        self,
        env: gym.Env,
        binding: EnvBinding,
        *,
        init_state: Sequence[float] | None = None,
        reset_seed: int = 0,
    ) -> None:
        super().__init__(env)
        self.binding = binding
        self.init_state = None if init_state is None else np.array(init_state, dtype=np.float64)
        self.reset_seed = int(reset_seed)
        n = binding.action_low.shape[0]
        self.action_space = gym.spaces.Box(-1.0, 1.0, (n,), dtype=np.float64)
        self.observation_space = _state_space(env.observation_space, binding)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset with ``seed`` (default: the task's fixed seed), then apply the start hook."""
        obs, info = self.env.reset(seed=self.reset_seed if seed is None else seed, options=options)
        obs = self.binding.start(self.env, self.init_state, obs)
        state = self.binding.state_of(self.env, obs)
        # The teaching loop hands info["state"] to the teacher: it must be this state.
        return state, {**info, "state": state}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step the env with the normalized ``action`` mapped onto its Box bounds."""
        a = self.binding.to_env(action).astype(self.env.action_space.dtype, copy=False)
        obs, reward, terminated, truncated, info = self.env.step(a)
        state = self.binding.state_of(self.env, obs)
        return state, float(reward), bool(terminated), bool(truncated), {**info, "state": state}


def _state_space(obs_space: gym.Space, binding: EnvBinding) -> gym.spaces.Box:
    n = binding.state_size
    if (binding.state is None and isinstance(obs_space, gym.spaces.Box)
            and int(np.prod(obs_space.shape)) == n):
        low = np.asarray(obs_space.low, dtype=np.float64).reshape(-1)
        high = np.asarray(obs_space.high, dtype=np.float64).reshape(-1)
        return gym.spaces.Box(low, high, (n,), dtype=np.float64)
    return gym.spaces.Box(-np.inf, np.inf, (n,), dtype=np.float64)


# --- building the task ------------------------------------------------------------------------


def make_grid(value: RBFSpec | Mapping[str, Any], key: str, state_size: int,
              names: Sequence[str] = (), action_dim: int | None = None) -> RBFSpec:
    """An RBF grid from an `RBFSpec` or a table of `FEATURE_KEYS`.

    ``action_counts`` (reward features only, ``action_dim`` given) adds Gaussians over each
    action entry in [-1, 1] after the state dims: the features then read [s, a].
    """
    if isinstance(value, RBFSpec):
        spec = value
    else:
        if not isinstance(value, Mapping):
            raise SoaprlError(f"{key}: expected a table with dims, lows, highs, counts")
        unknown = sorted(set(value) - set(FEATURE_KEYS))
        if unknown:
            raise SoaprlError(f"{key}: unknown key {unknown[0]!r}; allowed: {', '.join(FEATURE_KEYS)}")
        for required in ("dims", "lows", "highs", "counts"):
            if required not in value:
                raise SoaprlError(f"{key}: missing key {required!r}")
        dims = _ints(value["dims"], f"{key}.dims")
        n = len(dims)
        lows = _floats(value["lows"], f"{key}.lows", n)
        highs = _floats(value["highs"], f"{key}.highs", n)
        counts = _ints(value["counts"], f"{key}.counts", n)
        periodic = value.get("periodic", [False] * n)
        if not isinstance(periodic, list | tuple) or len(periodic) != n or not all(
                isinstance(p, bool) for p in periodic):
            raise SoaprlError(f"{key}.periodic: expected {n} booleans")
        for i, (lo, hi) in enumerate(zip(lows, highs, strict=True)):
            if not hi > lo:
                raise SoaprlError(f"{key}: bounds of dimension {dims[i]} are inverted or empty "
                                  f"(low {lo} >= high {hi})")
        if any(c < 2 for c in counts):
            raise SoaprlError(f"{key}.counts: need at least 2 centers per dimension, got {counts}")
        additive = value.get("additive", False)
        if not isinstance(additive, bool):
            raise SoaprlError(f"{key}.additive: expected true or false")
        total = sum(counts) if additive else math.prod(counts)
        if total > MAX_FEATURES:
            raise SoaprlError(f"{key}.counts: {counts} make {total:,} features, more than soaprl "
                              f"allows ({MAX_FEATURES:,}; see docs/troubleshooting.md, size limits)")
        if any(d < 0 or d >= state_size for d in dims):
            raise SoaprlError(f"{key}.dims: {dims} out of range for a state of {state_size} entries")
        scale = value.get("width_scale", 1.0)
        if not isinstance(scale, int | float) or isinstance(scale, bool) or not scale > 0:
            raise SoaprlError(f"{key}.width_scale: expected a positive number, got {scale!r}")
        normalized = value.get("normalized", True)
        if not isinstance(normalized, bool):
            raise SoaprlError(f"{key}.normalized: expected true or false")
        grid_names = value.get("names")
        if grid_names is None:
            grid_names = [names[d] for d in dims] if names else []
        if not isinstance(grid_names, list | tuple) or (grid_names and len(grid_names) != n):
            raise SoaprlError(f"{key}.names: expected {n} names")
        action_size = 0
        if "action_counts" in value:
            if action_dim is None:
                raise SoaprlError(f"{key}.action_counts: only reward features can read the action")
            a_counts = _ints(value["action_counts"], f"{key}.action_counts", action_dim)
            if any(c < 2 for c in a_counts):
                raise SoaprlError(f"{key}.action_counts: need at least 2 centers per action entry")
            action_size = action_dim
            dims = [*dims, *(state_size + i for i in range(action_dim))]
            lows, highs = [*lows, *([-1.0] * action_dim)], [*highs, *([1.0] * action_dim)]
            counts = [*counts, *a_counts]
            periodic = [*periodic, *([False] * action_dim)]
            if grid_names:
                grid_names = [*grid_names, *(f"a{i}" for i in range(action_dim))]
            total = sum(counts) if additive else math.prod(counts)
            if total > MAX_FEATURES:
                raise SoaprlError(f"{key}: {total:,} features with the action's, more than soaprl "
                                  f"allows ({MAX_FEATURES:,})")
        spec = RBFSpec.grid(dims, lows, highs, counts, state_size, width_scale=float(scale),
                            normalized=normalized, names=[str(x) for x in grid_names],
                            periodic=periodic, additive=additive, action_size=action_size)
    if spec.state_size != state_size:
        raise SoaprlError(f"{key}: the grid is over a state of {spec.state_size} entries, the "
                          f"task's state has {state_size}")
    return spec


def _ints(value: Any, key: str, n: int | None = None) -> list[int]:
    if not isinstance(value, list | tuple) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value) or not value:
        raise SoaprlError(f"{key}: expected a non-empty list of integers, got {value!r}")
    if n is not None and len(value) != n:
        raise SoaprlError(f"{key}: expected {n} entries (one per dim), got {len(value)}")
    return [int(v) for v in value]


def _floats(value: Any, key: str, n: int | None = None) -> list[float]:
    if not isinstance(value, list | tuple) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise SoaprlError(f"{key}: expected a list of numbers, got {value!r}")
    if n is not None and len(value) != n:
        raise SoaprlError(f"{key}: expected {n} entries, got {len(value)}")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise SoaprlError(f"{key}: numbers must be finite, got {value!r}")
    return out


def _make_raw(env: str | Callable[..., gym.Env], kwargs: Mapping[str, Any], max_steps: int | None,
              render_mode: str | None) -> gym.Env:
    extra = dict(kwargs)
    if render_mode is not None:
        extra["render_mode"] = render_mode
    cwd = _cwd()
    try:
        if isinstance(env, str):
            made = gym.make(env, max_episode_steps=max_steps, **extra)
        else:
            made = env(**extra)
            if max_steps is not None:
                made = gym.wrappers.TimeLimit(made, max_steps)
    except gym.error.Error as exc:
        text = _one_line(exc)
        if isinstance(env, str) and ("not found" in text.lower() or "doesn't exist" in text.lower()
                                     or isinstance(exc, gym.error.NameNotFound | gym.error.NamespaceNotFound
                                                   | gym.error.VersionNotFound)):
            raise SoaprlError(f"env: unknown gymnasium id {env!r} ({text})") from None
        raise SoaprlError(f"env: cannot make {env!r}: {text}") from None
    except TypeError as exc:
        raise SoaprlError(f"make_kwargs (or --env options): {env!r} does not take them: "
                          f"{_one_line(exc)}") from None
    except SoaprlError:
        raise
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # the user's factory (or the env's constructor)
        raise SoaprlError(f"env: making {getattr(env, '__name__', env)!r} raised "
                          f"{type(exc).__name__}: {_one_line(exc)}") from None
    finally:
        _keep_cwd(cwd)
    if not isinstance(made, gym.Env):
        raise SoaprlError(f"env: {env!r} made a {type(made).__name__}, not a gymnasium.Env")
    return made


def _action_bounds(space: gym.Space, low: Sequence[float] | None, high: Sequence[float] | None
                   ) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(space, gym.spaces.Box):
        raise SoaprlError(f"env: COACH needs a continuous Box action space, this env has "
                          f"{type(space).__name__} {space}")
    if len(space.shape) != 1:
        raise SoaprlError(f"env: the action space must be a vector (1-D Box), got shape {space.shape}")
    n = space.shape[0]
    lo = np.asarray(space.low, dtype=np.float64) if low is None else np.asarray(
        _floats(low, "action_low", n))
    hi = np.asarray(space.high, dtype=np.float64) if high is None else np.asarray(
        _floats(high, "action_high", n))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise SoaprlError("env: the action space has infinite bounds; give action_low and "
                          "action_high (what the policy's -1 and +1 mean)")
    if not np.all(hi > lo):
        raise SoaprlError(f"action_low/action_high: bounds inverted or empty ({lo} >= {hi})")
    return lo, hi


def _checked_controller(controller: Controller, binding: EnvBinding, n_act: int) -> Controller:
    """The controller in the policy's normalized units, refusing a wrong shape or NaN."""

    def normalized(state: np.ndarray) -> np.ndarray:
        answer = _call(controller, "controller", state)
        if answer is None:
            raise SoaprlError("controller: returned None, not an action")
        a = _numbers(answer, "controller")
        if a.size != n_act:
            raise SoaprlError(f"controller: returned shape {a.shape}, the env has {n_act} action "
                              "dimension(s)")
        if not np.all(np.isfinite(a)):
            raise SoaprlError(f"controller: returned a non-finite action {a.reshape(-1).tolist()} "
                              f"for state {np.asarray(state).tolist()}")
        return binding.to_normalized(a)

    return normalized


def _keys(keys: Mapping[str, Any] | None, n_act: int) -> dict[str, tuple[int, int]]:
    if not keys:
        default = {"left": (0, -1), "right": (0, 1), "down": (1, -1), "up": (1, 1)}
        return {k: v for k, v in default.items() if v[0] < n_act}
    out: dict[str, tuple[int, int]] = {}
    for direction, value in keys.items():
        if direction not in DIRECTIONS:
            raise SoaprlError(f"keys: unknown direction {direction!r}; choose from {', '.join(DIRECTIONS)}")
        if (not isinstance(value, list | tuple) or len(value) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            raise SoaprlError(f"keys.{direction}: expected [action dimension, sign], got {value!r}")
        dim, sign = int(value[0]), int(value[1])
        if not 0 <= dim < n_act or sign not in (-1, 1):
            raise SoaprlError(f"keys.{direction}: dimension must be in 0..{n_act - 1} and sign "
                              f"-1 or +1, got {value!r}")
        out[direction] = (dim, sign)
    return out


def _scenario_options(key: str, table: Mapping[str, Any], defaults: Mapping[str, Any]
                      ) -> tuple[str, dict[str, Any], bool]:
    allowed = ("description", "start_state", "make_kwargs", "reset_seed", "reuse")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise SoaprlError(f"{key}: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    description = table.get("description", "")
    if not isinstance(description, str):
        raise SoaprlError(f"{key}.description: expected a string")
    options = dict(defaults)
    kwargs = table.get("make_kwargs", {})
    if not isinstance(kwargs, Mapping):
        raise SoaprlError(f"{key}.make_kwargs: expected a table")
    clash = sorted(set(kwargs) & set(RESERVED_OPTIONS))
    if clash:
        raise SoaprlError(f"{key}.make_kwargs: {clash[0]!r} is not an env keyword here")
    options.update(kwargs)
    if table.get("start_state") is False:
        # Unset: this scenario starts where the env's own reset puts it (its reset seed).
        options.pop("init_state", None)
    elif "start_state" in table:
        options["init_state"] = tuple(_floats(table["start_state"], f"{key}.start_state"))
    if "reset_seed" in table:
        seed = table["reset_seed"]
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise SoaprlError(f"{key}.reset_seed: expected an integer >= 0")
        options["seed"] = seed
    reuse = table.get("reuse", True)
    if not isinstance(reuse, bool):
        raise SoaprlError(f"{key}.reuse: expected true or false")
    return description, options, reuse


def _reference(value: ReferenceReward | Mapping[str, Any] | None, state_size: int,
               folder: Path | None) -> ReferenceReward | None:
    if value is None or isinstance(value, ReferenceReward):
        return value
    if not isinstance(value, Mapping):
        raise SoaprlError("reference_reward: expected a table with function, lows, highs")
    allowed = ("function", "lows", "highs", "description")
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        raise SoaprlError(f"reference_reward: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    for required in ("function", "lows", "highs"):
        if required not in value:
            raise SoaprlError(f"reference_reward: missing key {required!r}")
    fn = _callable(value["function"], "reference_reward.function", folder)
    lows = np.asarray(_floats(value["lows"], "reference_reward.lows", state_size))
    highs = np.asarray(_floats(value["highs"], "reference_reward.highs", state_size))
    if not np.all(highs >= lows):
        raise SoaprlError("reference_reward: bounds inverted (a low above its high)")
    description = str(value.get("description", "the task's engineered reward"))

    def reward(states: np.ndarray) -> np.ndarray:
        out = _numbers(_call(fn, "reference_reward.function", np.asarray(states, dtype=np.float64)),
                       "reference_reward.function")
        if out.shape[0] != len(states) or not np.all(np.isfinite(out)):
            raise SoaprlError(f"reference_reward.function: must return {len(states)} finite "
                              f"rewards for {len(states)} states, got shape {out.shape}")
        return out

    def states(rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(lows, highs, size=(n, state_size))

    reward(states(np.random.default_rng(0), 4))  # fails now, not in the middle of a report
    return ReferenceReward(reward=reward, states=states,
                           description=f"{description}; states uniform over the box "
                                       f"{lows.tolist()} .. {highs.tolist()}")


def gym_task(
    name: str,
    env: str | Callable[..., gym.Env],
    *,
    controller: Controller | str,
    policy_features: RBFSpec | Mapping[str, Any],
    reward_features: RBFSpec | Mapping[str, Any] | None = None,
    success: Callable[[Episode], bool] | str | None = None,
    success_return: float | None = None,
    failure: Callable[[Episode], bool] | str | None = None,
    preference: Callable[[Episode], float] | str | None = None,
    make_kwargs: Mapping[str, Any] | None = None,
    state: StateFn | str | None = None,
    state_names: Sequence[str] = (),
    start_state: Sequence[float] | None = None,
    start_hook: StartHook | str | None = None,
    reset_seed: int = 0,
    max_steps: int | None = None,
    dt: float | None = None,
    action_low: Sequence[float] | None = None,
    action_high: Sequence[float] | None = None,
    scenarios: Mapping[str, Mapping[str, Any]] | None = None,
    reference_reward: ReferenceReward | Mapping[str, Any] | None = None,
    keys: Mapping[str, Sequence[int]] | None = None,
    description: str = "",
    absorbing: bool | None = None,
    soap_update: str | None = None,
    soap_green_light: bool | None = None,
    outcome: Mapping[str, str] | None = None,
    coach: Mapping[str, Any] | None = None,
    alone_seeds: Sequence[int] = (),
    green_light_alone: bool = False,
    search: Mapping[str, Any] | None = None,
    source: str = "python",
    source_hash: str | None = None,
    folder: Path | None = None,
) -> Task:
    """A task over the gymnasium env ``env`` (a registered id, ``"module:factory"`` or a callable).

    Every ``module:function`` string is resolved (against ``folder`` first, see
    `resolve`); docs/tasks.md describes each argument under its task-file key.
    ``success`` (Episode -> bool) or ``success_return`` (the env return that counts as done)
    is the simulated teacher's green light; ``failure`` (Episode -> bool, default: the env
    terminated the episode) marks RL rollouts that failed, for restarts; ``preference``
    (Episode -> score, default: the env's return) is what the simulated teacher compares.
    """
    if not isinstance(name, str) or not name or "/" in name or name.endswith(".toml"):
        raise SoaprlError(f"name: a task name must be a non-empty string without '/', got {name!r}")
    if any(ord(c) < 32 or ord(c) == 127 for c in name) or name != name.strip():
        # It becomes part of file names (default session paths) and of one-line messages.
        raise SoaprlError(f"name: a task name must not hold control characters (NUL, newline, "
                          f"tab) or start or end with a space, got {name!r}")
    if (success is None) == (success_return is None):
        raise SoaprlError("success: give exactly one of success (module:function(episode) -> bool) "
                          "and success_return (a number)")
    if success_return is not None and (not isinstance(success_return, int | float)
                                       or isinstance(success_return, bool)
                                       or not math.isfinite(success_return)):
        raise SoaprlError(f"success_return: expected a finite number, got {success_return!r}")
    if not isinstance(reset_seed, int) or isinstance(reset_seed, bool) or reset_seed < 0:
        raise SoaprlError(f"reset_seed: expected an integer >= 0, got {reset_seed!r}")
    if max_steps is not None:
        check_int(max_steps, "max_steps", high=MAX_STEPS)
    base_kwargs = dict(make_kwargs or {})
    clash = sorted(set(base_kwargs) & set(RESERVED_OPTIONS))
    if clash:
        raise SoaprlError(f"make_kwargs: {clash[0]!r} is set by soaprl, not here")
    factory = env
    if isinstance(env, str) and ":" in env and not _ENV_ID.search(env):
        factory = _callable(env, "env", folder)
    elif not isinstance(env, str) and not callable(env):
        raise SoaprlError(f"env: expected a gymnasium id, 'module:factory' or a callable, got {env!r}")
    control = _callable(controller, "controller", folder)
    state_fn = _callable(state, "state", folder)
    hook = _callable(start_hook, "start_hook", folder)
    success_fn = _callable(success, "success", folder)
    failure_fn = _callable(failure, "failure", folder)
    preference_fn = _callable(preference, "preference", folder)
    if start_state is not None and hook is None:
        raise SoaprlError("start_state: a fixed start state needs a start_hook "
                          "(module:function(env, state) -> observation)")
    init_state = None if start_state is None else tuple(_floats(start_state, "start_state"))

    # Build the env once: its spaces, step cap, dt, the state and the controller are checked now.
    probe = _make_raw(factory, base_kwargs, max_steps, None)
    try:
        low, high = _action_bounds(probe.action_space, action_low, action_high)
        n_act = int(low.shape[0])
        spec_steps = probe.spec.max_episode_steps if probe.spec is not None else None
        steps = max_steps if max_steps is not None else spec_steps
        if steps is None:
            raise SoaprlError("max_steps: the env declares no step cap; set max_steps")
        check_int(steps, "max_steps (the env's step cap)", high=MAX_STEPS)
        if dt is None:
            dt = getattr(probe.unwrapped, "dt", None)
            if dt is None:
                raise SoaprlError("dt: the env has no dt attribute; set dt (seconds per step)")
        if not isinstance(dt, int | float) or isinstance(dt, bool) or not (math.isfinite(dt) and dt > 0):
            raise SoaprlError(f"dt: expected a positive number of seconds, got {dt!r}")
        try:
            obs, _ = probe.reset(seed=reset_seed)
        except Exception as exc:
            raise SoaprlError(f"env: reset(seed={reset_seed}) failed: {_one_line(exc)}") from None
        first = _numbers(obs if state_fn is None else _call(state_fn, "state", probe, obs),
                         "state" if state_fn is not None else "the env's observation")
        failed = None if failure_fn is None else functools.partial(_verdict, failure_fn, "failure")
        # Guarded where they are kept: every caller (the teaching env, the RL rollouts) gets
        # one-line errors from them.
        guarded_state = None if state_fn is None else functools.partial(_state_answer, state_fn)
        guarded_hook = None if hook is None else functools.partial(_call, hook, "start_hook")
        binding = EnvBinding(low, high, int(first.shape[0]), guarded_state, guarded_hook, failed)
        if init_state is not None:
            obs = _call(binding.start, "start_hook", probe, np.array(init_state), obs)
            first = binding.state_of(probe, obs)
        if not np.all(np.isfinite(first)):
            raise SoaprlError(f"state: the start state is not finite: {first.tolist()}")
        teacher_action = _checked_controller(control, binding, n_act)
        _call(teacher_action, "controller", first)
    finally:
        probe.close()
    size = binding.state_size
    names = tuple(str(s) for s in state_names)
    if names and len(names) != size:
        raise SoaprlError(f"state_names: expected {size} names, got {len(names)}")
    p_spec = make_grid(policy_features, "policy_features", size, names)
    r_spec = p_spec if reward_features is None else make_grid(reward_features, "reward_features", size,
                                                              names, action_dim=n_act)
    reference = _reference(reference_reward, size, folder)
    directions = _keys(keys, n_act)
    outcome_hook = None if outcome is None else outcome_templates(outcome)
    defaults: dict[str, Any] = {} if init_state is None else {"init_state": init_state}

    def make_env(*, init_state: Sequence[float] | None = None, seed: int | None = None,
                 max_steps: int | None = None, render_mode: str | None = None,
                 **kwargs: Any) -> GymTaskEnv:
        raw = _make_raw(factory, {**base_kwargs, **kwargs}, max_steps or steps, render_mode)
        made = GymTaskEnv(raw, binding, init_state=init_state,
                          reset_seed=reset_seed if seed is None else seed)
        made.soaprl_task = name  # LearnedReward refuses a reward of another task
        return made

    if success_fn is not None:
        solved: Callable[[Episode], bool] = lambda ep: _verdict(success_fn, "success", ep)  # noqa: E731
    else:
        threshold = float(success_return)  # type: ignore[arg-type]
        solved = lambda ep: ep.baseline_return >= threshold  # noqa: E731
    score: Callable[[Episode], float] = (
        (lambda ep: _score(preference_fn, "preference", ep)) if preference_fn is not None
        else (lambda ep: ep.baseline_return))

    def make_teacher(noise: TeacherNoise, rng: np.random.Generator, env: gym.Env) -> ReferenceTeacher:
        # A myopic teacher weighs the env's per-step rewards; episodes are deterministic (one
        # reset seed), so replaying an episode's actions gives them (only when it asks).
        replay = _replay_rewards(env) if preference_fn is None else None
        return ReferenceTeacher(teacher_action, noise, rng, outcome=score, satisfied=solved,
                                step_rewards=replay)

    nominal_text = description or f"{name}: the teaching env"
    found: dict[str, Scenario] = {"nominal": Scenario("nominal", nominal_text, dict(defaults))}
    for scen_name, table in (scenarios or {}).items():
        if not isinstance(table, Mapping):
            raise SoaprlError(f"scenarios.{scen_name}: expected a table")
        text, options, reuse = _scenario_options(f"scenarios.{scen_name}", table, defaults)
        if "init_state" in options and hook is None:
            raise SoaprlError(f"scenarios.{scen_name}.start_state: needs a start_hook")
        if table.get("make_kwargs"):
            # Made once now: a bad keyword shows at load, not in train after files exist.
            extra = {k: v for k, v in options.items() if k not in RESERVED_OPTIONS}
            try:
                _make_raw(factory, {**base_kwargs, **extra}, steps, None).close()
            except SoaprlError as exc:
                raise SoaprlError(f"scenarios.{scen_name}.make_kwargs: {exc}") from None
        found[scen_name] = Scenario(scen_name, text or scen_name, options, reuse)

    return Task(
        name=name,
        dt=float(dt),
        action_dim=n_act,
        policy_features=lambda: p_spec,
        reward_features=lambda: r_spec,
        make_env=make_env,
        make_teacher=make_teacher,
        solved=solved,
        default_env_options=defaults,
        scenarios=found,
        make_rollout=None,
        reference_reward=reference,
        keyboard_view=None,
        keys=directions,
        max_steps=int(steps),
        source=source,
        source_hash=source_hash,
        outcome_text=outcome_hook,
        coach=_coach(coach),
        search_defaults=_search(search),
        alone_seeds=tuple(_ints(list(alone_seeds), "alone_seeds")) if alone_seeds else (),
        green_light_alone=_bool(green_light_alone, "green_light_alone"),
        **_reward_learning(absorbing, soap_update, soap_green_light, r_spec),
    )


def _bool(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise SoaprlError(f"{key}: expected true or false, got {value!r}")
    return value


#: The exploration settings a task file's ``[search]`` table may hold (PoWER's and CEM's alike);
#: PoWER's own are `soaprl.rl.search.POWER_KEYS`.
SEARCH_KEYS = ("sigma", "sigma_min")


def _power_setting(key: str, value: Any) -> Any:
    """A ``[search]`` setting of PoWER's own, checked: flags true or false, ``consensus`` a
    share in [0, 1]."""
    if key != "consensus":
        return _bool(value, f"search.{key}")
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
        raise SoaprlError(f"search.consensus: expected a share from 0 to 1 (0.9: nine members in "
                          f"ten must agree), got {value!r}")
    return float(value)


def _search(value: Mapping[str, Any] | None) -> dict[str, dict[str, Any]]:
    """The task's policy-search defaults: ``sigma`` (a number or ``"auto"``, default auto),
    ``sigma_min`` (default: auto with an auto sigma, else the method's own) and PoWER's
    ``floor_at_start`` and ``success_rule`` (true or false) and ``consensus`` (a share; default
    PoWER's, off)."""
    table = dict(value or {})
    unknown = sorted(set(table) - set(SEARCH_KEYS) - set(POWER_KEYS))
    if unknown:
        raise SoaprlError(f"search: unknown key {unknown[0]!r}; allowed: "
                          f"{', '.join(SEARCH_KEYS + POWER_KEYS)}")
    power_only = {key: _power_setting(key, table.pop(key)) for key in POWER_KEYS if key in table}
    for key, v in table.items():
        if v != "auto" and (isinstance(v, bool) or not isinstance(v, int | float)
                            or not (math.isfinite(v) and v > 0)):
            raise SoaprlError(f"search.{key}: expected a positive number or \"auto\", got {v!r}")
    sigma = table.get("sigma", "auto")
    chosen = {"sigma": sigma}
    if "sigma_min" in table or sigma == "auto":
        chosen["sigma_min"] = table.get("sigma_min", "auto")
    return {"power": {**chosen, **power_only}, "cem": dict(chosen)}


#: The COACH settings a task file's ``[coach]`` table may hold.
COACH_KEYS = ("step_rule", "error_magnitude", "beta")


def _coach(value: Mapping[str, Any] | None) -> dict[str, Any]:
    """The task's COACH settings: `TASK_FILE_COACH`, then the ``coach`` table's (checked now)."""
    from soaprl.coach import TASK_FILE_COACH, CoachConfig

    table = dict(value or {})
    unknown = sorted(set(table) - set(COACH_KEYS))
    if unknown:
        raise SoaprlError(f"coach: unknown key {unknown[0]!r}; allowed: {', '.join(COACH_KEYS)}")
    settings = {**TASK_FILE_COACH, **table}
    if "step_rule" in table and table["step_rule"] == "plain" and "error_magnitude" not in table:
        # The plain step's e is not in action units: its own default, not the normalized one's.
        settings["error_magnitude"] = CoachConfig.error_magnitude
    try:
        CoachConfig(**settings)
    except (SoaprlError, TypeError) as exc:
        raise SoaprlError(f"coach: {exc}") from None
    return settings


#: What a task file's learned rewards use when it does not say (docs/objectives.md, "Defaults").
TASK_FILE_ABSORBING = True
TASK_FILE_SOAP_UPDATE = RECOMMENDED_SOAP["update"]
TASK_FILE_SOAP_GREEN_LIGHT = RECOMMENDED_SOAP["green_light"]


def _reward_learning(absorbing: bool | None, update: str | None, green: bool | None,
                     r_spec: RBFSpec) -> dict[str, Any]:
    """The Task's reward-learning settings, the task file's defaults filling the gaps."""
    from soaprl.objectives.reward import check_absorbing_spec
    from soaprl.objectives.soap import check_update

    for key, value in (("absorbing", absorbing), ("soap_green_light", green)):
        if value is not None and not isinstance(value, bool):
            raise SoaprlError(f"{key}: expected true or false, got {value!r}")
    absorbing = TASK_FILE_ABSORBING if absorbing is None else absorbing
    if absorbing:
        try:
            check_absorbing_spec(r_spec)
        except SoaprlError as exc:
            raise SoaprlError(f"absorbing: {exc}") from None
    try:
        update = check_update(TASK_FILE_SOAP_UPDATE if update is None else update)
    except SoaprlError as exc:
        raise SoaprlError(f"soap_update: {exc}") from None
    return {"absorbing": absorbing, "soap_update": update,
            "soap_green_light": TASK_FILE_SOAP_GREEN_LIGHT if green is None else green}


def _replay_rewards(env: gym.Env) -> Callable[[Episode], np.ndarray]:
    """The env's per-step rewards of an episode, by replaying its actions from the env's reset
    (the teacher checks that they add up to the episode's return)."""

    def rewards(ep: Episode) -> np.ndarray:
        env.reset()
        out = []
        for action in ep.actions:
            _, r, terminated, truncated, _ = env.step(action)
            out.append(float(r))
            if terminated or truncated:
                break
        return np.array(out)

    return rewards


def _call(fn: Callable[..., Any], key: str, *args: Any) -> Any:
    """Call a task file's function; what it raises (``SystemExit`` included: a controller's
    ``sys.exit(0)`` must not end the command with success) becomes a one-line error naming
    ``key``. Ctrl-C still interrupts."""
    cwd = _cwd()
    try:
        return fn(*args)
    except (SoaprlError, KeyboardInterrupt):
        raise
    except BaseException as exc:  # GeneratorExit, a bare BaseException: still the function's error
        raise SoaprlError(f"{key}: raised {type(exc).__name__}: {_one_line(exc)}") from None
    finally:
        _keep_cwd(cwd)


def _cwd() -> str | None:
    try:
        return os.getcwd()
    except OSError:
        return None


def _keep_cwd(cwd: str | None) -> None:
    """Undo a task function's ``os.chdir``: the command's relative outputs stay where it said."""
    if cwd is not None and _cwd() != cwd:
        with contextlib.suppress(OSError):
            os.chdir(cwd)


def _numbers(value: Any, key: str) -> np.ndarray:
    """A user function's answer as a flat float64 array; a string, None or ragged list is refused."""
    if value is None or isinstance(value, str | bytes):
        raise SoaprlError(f"{key}: returned {type(value).__name__} {value!r:.60}, not numbers")
    try:
        return np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError) as exc:
        raise SoaprlError(f"{key}: returned {type(value).__name__}, not numbers "
                          f"({_one_line(exc)})") from None


def _state_answer(fn: StateFn, env: gym.Env, obs: Any) -> np.ndarray:
    """``state(env, obs)`` as numbers (the RL rollouts step it too: no string reaches them)."""
    return _numbers(_call(fn, "state", env, obs), "state")


def _verdict(fn: Callable[[Episode], Any], key: str, episode: Episode) -> bool:
    """A user test (success, failure) answered with True or False, nothing else."""
    answer = _call(fn, key, episode)
    if not isinstance(answer, bool | np.bool_):
        raise SoaprlError(f"{key}: must return True or False, got {type(answer).__name__} {answer!r:.60}")
    return bool(answer)


def _score(fn: Callable[[Episode], Any], key: str, episode: Episode) -> float:
    """A user score (preference) answered with one finite number."""
    answer = _call(fn, key, episode)
    if isinstance(answer, bool) or not isinstance(answer, int | float | np.integer | np.floating):
        raise SoaprlError(f"{key}: must return a number, got {type(answer).__name__} {answer!r:.60}")
    try:
        value = float(answer)
    except OverflowError:  # an int beyond float's range (10**400)
        value = math.inf if answer > 0 else -math.inf
    if not math.isfinite(value):
        raise SoaprlError(f"{key}: returned {value} for episode {episode.index}; a score must be "
                          "finite to compare episodes")
    return value


class _CallableModule(types.ModuleType):
    """This module, callable as [`gym_task`][soaprl.gym_task.gym_task].

    ``soaprl.gym_task`` is the documented function, but importing this module (as loading a
    task file does) makes Python set the package's attribute of that name to the module. A
    module that calls [`gym_task`][soaprl.gym_task.gym_task] keeps ``soaprl.gym_task(...)`` working either
    way.
    """

    def __call__(self, *args: Any, **kwargs: Any) -> Task:
        return gym_task(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
