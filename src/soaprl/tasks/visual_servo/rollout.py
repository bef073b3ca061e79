"""RL on the visual-servoing task: a compiled whole-episode kernel and one pure training run.

An episode is one call of `visual_servo_episode`: the env's own step kernel
(`soaprl.tasks.visual_servo.env.visual_servo_step`), the policy a = clip(Theta f(s), -1, 1)
over `soaprl.features.rbf_into` features (441 over (x, y, xdot, ydot)) and, when a
learned reward is given, r(s) = w . phi(s) over its features (25 over (x, y)); nothing runs
in Python per step. `reference_visual_servo_episode` is its plain-Python twin (stepping
`VisualServoEnv` with a [`LinearPolicy`][soaprl.policy.LinearPolicy]),
which the tests hold it to.

Return conventions (the same as the rest of the project):

* **baseline return** (eq. 8): the sum of the env's step rewards, -100 |(x, y)| of the state
  each step leads to, s_1 .. s_T (what ``env.step`` returns and teaching records);
* **learned return**: the sum of w . phi(s_t) over the states actions were taken in,
  s_0 .. s_{T-1} (the states SOAP and the IRL learners sum features over).

`train_visual_servo_run` is one RL run from scratch on a (transfer) env: parameter-space
exploration by the search of `soaprl.rl.search`, one perturbed parameter vector per
episode, and the per-episode baseline return, the return under the optimized reward and the
learned reward's return. It is pure: the numbers depend only on its arguments.

**Policy parameterizations** (`VS_POLICIES`, `policy_parameterization`): what the
search explores. ``grid`` is the teaching policy's own 441 features with every weight free
(882 parameters on two joints); ``p`` is a saturating proportional controller,
a_k = clip(sum_d K_kd tanh(s_d), -1, 1) over the image position (x, y) (4 gains), and ``pd``
adds the image velocities (8 gains). Both gain policies are linear policies over a 2 x 2 (x 2 x 2)
normalized RBF grid whose weights are a fixed linear map of the gains: with centers at +-1
and width 1, g_+(s) - g_-(s) = tanh(s) per axis, so the kernel and its Python twin run them
unchanged. A gain policy has no constant term: the arm holds still when the target is at the
image centre, and exploration never drives the camera off at a constant speed.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, rbf_into
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.rl.loop import run_policy_search
from soaprl.rl.rollout import EpisodeOutcome
from soaprl.rl.search import make_search
from soaprl.tasks.visual_servo.env import (
    OBS_SIZE,
    STATE_SIZE,
    VisualServoEnv,
    visual_servo_reset,
    visual_servo_step,
)
from soaprl.tasks.visual_servo.task import (
    TASK_NAME,
    TRANSFER_ENV_OPTIONS,
    VELOCITY_RANGE,
    make_visual_servo_env,
    visual_servo_policy_features,
    visual_servo_reward_features,
)

#: Policy parameterizations of `train_visual_servo_run` (see the module docstring).
VS_POLICIES = ("grid", "p", "pd")

#: Search settings per policy parameterization and method, tuned on the locked arm with 100
#: episodes (docs/visual_servo.md, "Transfer").
#:
#: ``grid``: the features are normalized and spread over 441 cells, so a weight perturbation of
#: sigma moves the action at a state by only ~0.1 sigma; larger sigmas (0.6-3) lose the target
#: for good in some runs (error ~1.0), smaller ones (<= 0.1) barely leave the start. Without
#: sigma adaptation and with a greedy return transform (beta 10) the 100-episode budget goes
#: furthest; the decay of 0.98 leaves sigma ~0.04 at the end, so the last episodes show the
#: learned policy rather than exploration.
#:
#: ``p`` / ``pd``: the reference IBVS corresponds to gains of about -3.7 (A3 on x) and +2.5 (A6 on
#: y), and the best controllers the search finds use gains of 10-25 (near bang-bang; the arm is
#: kinematic, nothing penalizes that), so sigma starts at 2 and decays to 0.73 over 100 episodes.
#: A greedy update (the 5 best rollouts, beta 10) converges fastest; with the start rolled out
#: first (``roll_out_start``) no run loses the target. Measured over 2 x 20 runs per reward
#: (docs/visual_servo.md): baseline error after 100 episodes 0.006 (sigma 0.5: 0.019, 1: 0.009,
#: 3-4: 0.005-0.006), CEM 0.04-0.19, ``pd`` 0.10-0.22 (its 8 gains learn more slowly).
VS_SEARCH_OPTIONS: dict[str, dict[str, dict[str, Any]]] = {
    "grid": {
        "power": {"sigma": 0.3, "sigma_min": 0.02, "sigma_decay": 0.98, "adapt": False, "n_best": 10,
                  "beta": 10.0},
        "cem": {"sigma": 0.3, "sigma_min": 0.02, "population": 5, "elite_frac": 0.4, "smoothing": 0.5},
    },
    "p": {
        "power": {"sigma": 2.0, "sigma_min": 0.02, "sigma_decay": 0.99, "adapt": False, "n_best": 5,
                  "beta": 10.0},
        "cem": {"sigma": 1.0, "sigma_min": 0.05, "population": 5, "elite_frac": 0.4, "smoothing": 0.5},
    },
    "pd": {
        "power": {"sigma": 1.0, "sigma_min": 0.02, "sigma_decay": 0.99, "adapt": False, "n_best": 5,
                  "beta": 10.0},
        "cem": {"sigma": 1.0, "sigma_min": 0.05, "population": 5, "elite_frac": 0.4, "smoothing": 0.5},
    },
}
#: Whether a run's first episode rolls out the start policy itself (see
#: `train_visual_servo_run`), per policy parameterization. Off for ``grid``, whose tuned
#: settings were measured without it.
VS_ROLL_OUT_START: dict[str, bool] = {"grid": False, "p": True, "pd": True}


@dataclass(frozen=True, eq=False)
class VSPolicyParameterization:
    """What the search explores: parameters p mapped to the weights of a = clip(Theta f(s), -1, 1).

    ``basis`` is the (action_dim x n_features, n_params) matrix with flat Theta = basis @ p, or
    None when every weight is a parameter (Theta = p).
    """

    name: str
    """One of `VS_POLICIES`."""
    spec: RBFSpec
    """The policy features f(s) the kernel evaluates."""
    action_dim: int
    """Number of active joints."""
    basis: np.ndarray | None = None
    """Flat Theta = basis @ p; None: the parameters are the weights."""

    @property
    def n_weights(self) -> int:
        """Length of the flat Theta: action dims x features."""
        return self.action_dim * self.spec.n_features

    @property
    def n_params(self) -> int:
        """Length of the parameter vector the search explores."""
        return self.n_weights if self.basis is None else int(self.basis.shape[1])

    def weights(self, params: np.ndarray) -> np.ndarray:
        """The flat Theta for ``params`` (a copy)."""
        params = np.asarray(params, dtype=np.float64).reshape(-1)
        if params.size != self.n_params:
            raise SoaprlError(f"the {self.name} policy has {self.n_params} parameters, got {params.size}")
        return params.copy() if self.basis is None else self.basis @ params

    def policy(self, params: np.ndarray) -> LinearPolicy:
        """The [`LinearPolicy`][soaprl.policy.LinearPolicy] these parameters define."""
        return LinearPolicy(self.spec, self.weights(params).reshape(self.action_dim, -1))


def gain_features(dims: Sequence[int]) -> RBFSpec:
    """Normalized 2-per-axis RBF grid over observation entries ``dims`` whose odd part is tanh.

    Centers at -r and +r (r = 1 for x, y; `VELOCITY_RANGE`
    for the velocities), width r: along each axis g_+(s) - g_-(s) = tanh(s / r).
    """
    ranges = [1.0 if d < 2 else VELOCITY_RANGE for d in dims]
    names = ("x", "y", "xdot", "ydot")
    return RBFSpec.grid(
        dims=tuple(int(d) for d in dims),
        lows=tuple(-r for r in ranges),
        highs=tuple(ranges),
        counts=(2,) * len(dims),
        state_size=OBS_SIZE,
        width_scale=0.5,
        names=tuple(names[d] for d in dims),
    )


def gain_basis(spec: RBFSpec, action_dim: int) -> np.ndarray:
    """The map from gains K (action_dim x covered dims, row-major) to the flat weights over ``spec``.

    Column (k, d) puts sign(center along d) on joint k's features, so that joint's action is
    sum_d K_kd (g_+(s_d) - g_-(s_d)) (the other axes' normalized features sum to 1).
    """
    grids = np.meshgrid(*[np.sign(np.asarray(c)) for c in spec.centers], indexing="ij")
    signs = np.stack([g.reshape(-1) for g in grids], axis=1)  # (n_features, n_dims)
    n_feat, n_dims = signs.shape
    basis = np.zeros((action_dim * n_feat, action_dim * n_dims))
    for k in range(action_dim):
        basis[k * n_feat : (k + 1) * n_feat, k * n_dims : (k + 1) * n_dims] = signs
    return basis


def policy_features(name: str) -> RBFSpec:
    """The features of the policy parameterization called ``name`` (`VS_POLICIES`)."""
    if name == "grid":
        return visual_servo_policy_features()
    if name in ("p", "pd"):
        return gain_features((0, 1) if name == "p" else (0, 1, 2, 3))
    raise SoaprlError(f"unknown visual-servo policy {name!r}; choose from {', '.join(VS_POLICIES)}")


def policy_parameterization(name: str, action_dim: int = 2) -> VSPolicyParameterization:
    """The parameterization called ``name`` (`VS_POLICIES`) for ``action_dim`` joints."""
    if action_dim < 1:
        raise SoaprlError(f"action_dim must be >= 1, got {action_dim}")
    spec = policy_features(name)
    basis = None if name == "grid" else gain_basis(spec, action_dim)
    return VSPolicyParameterization(name, spec, action_dim, basis)


@njit(cache=True)
def visual_servo_episode(
    q0,
    params,
    path,
    active,
    theta,
    p_dims,
    p_centers,
    p_counts,
    p_widths,
    p_normalized,
    w,
    r_dims,
    r_centers,
    r_counts,
    r_widths,
    r_normalized,
    max_steps,
    states_out,
):  # noqa: ANN001
    """One episode from joints ``q0``; returns (baseline return, learned return).

    ``theta`` is (n_active, n_policy_features); ``w`` the learned reward's effective weights
    (length 0: no learned reward, its return is 0). When ``states_out`` has ``max_steps`` rows
    the full simulator states s_0 .. s_{T-1} are written there.
    """
    record = states_out.shape[0] >= max_steps
    n_act = theta.shape[0]
    n_feat = theta.shape[1]
    has_reward = w.shape[0] > 0
    f = np.empty(n_feat)
    phi = np.empty(max(w.shape[0], 1))
    action = np.empty(n_act)
    s = np.empty(STATE_SIZE)
    nxt = np.empty(STATE_SIZE)
    visual_servo_reset(q0, params, path, s)
    base = 0.0
    learned = 0.0
    for t in range(max_steps):
        if record:
            for j in range(STATE_SIZE):
                states_out[t, j] = s[j]
        # The observation is the state's prefix, so the feature kernels read s directly.
        rbf_into(s, p_dims, p_centers, p_counts, p_widths, p_normalized, f)
        for k in range(n_act):
            a = 0.0
            for i in range(n_feat):
                a += theta[k, i] * f[i]
            action[k] = min(max(a, -1.0), 1.0)
        if has_reward:
            rbf_into(s, r_dims, r_centers, r_counts, r_widths, r_normalized, phi)
            r = 0.0
            for i in range(w.shape[0]):
                r += w[i] * phi[i]
            learned += r
        base += visual_servo_step(s, action, active, params, path, nxt)
        s, nxt = nxt, s
    return base, learned


@dataclass(frozen=True)
class VSEpisodeOutcome:
    """What one visual-servoing episode measured."""

    baseline_return: float
    """Sum of eq. 8 over s_1 .. s_T (the env's step rewards)."""
    learned_return: float
    """Sum of the learned reward over s_0 .. s_{T-1} (0.0 without one)."""
    states: np.ndarray | None = None
    """Full simulator states s_0 .. s_{T-1}, shape (T, 20), when recorded."""


class VisualServoRollout:
    """Runs visual-servoing episodes of a linear RBF policy through `visual_servo_episode`.

    ``env_options`` are the task env's options (default: the transfer env, A1 + A4 locked,
    A3 + A6 active); ``reward`` a learned reward to measure every episode by (None: none).
    The kernel's arrays are built once here, so a call costs only the episode.
    """

    def __init__(
        self,
        env_options: Mapping[str, Any] | None = None,
        *,
        policy_spec: RBFSpec | None = None,
        reward: LinearReward | None = None,
    ) -> None:
        options = dict(TRANSFER_ENV_OPTIONS if env_options is None else env_options)
        if options.get("render_mode") is not None:
            raise SoaprlError("the compiled visual-servo rollout does not render")
        self.env: VisualServoEnv = make_visual_servo_env(**options)
        if self.env.init_q_noise > 0:
            # The kernel starts every episode at home; a noisy start would need the env's
            # random stream per episode, which a compiled episode does not have.
            raise SoaprlError("the compiled visual-servo rollout needs init_q_noise = 0")
        self.env_options = options
        self.policy_spec = policy_spec or visual_servo_policy_features()
        if self.policy_spec.state_size != OBS_SIZE:
            raise SoaprlError(f"visual-servo policy features must be over a {OBS_SIZE}-entry state")
        self.reward = reward
        if reward is not None:
            reward.check_task(TASK_NAME)
            if reward.spec.state_size != OBS_SIZE:
                raise SoaprlError(f"visual-servo reward features must be over a {OBS_SIZE}-entry state")
            # Fixed-duration episodes: an absorbing end's shift and constant cancel, kept for one rule.
            w, self.return_offset = reward.step_weights(self.env.max_steps)
            self._w = np.ascontiguousarray(w, dtype=np.float64)
            self._r = reward.spec.kernel_arrays()
            self._r_norm = reward.spec.normalized
        else:
            self._w = np.zeros(0)
            self.return_offset = 0.0
            self._r = visual_servo_reward_features().kernel_arrays()
            self._r_norm = True
        self._p = self.policy_spec.kernel_arrays()
        self.action_dim = len(self.env.active_joints)
        self.max_steps = self.env.max_steps
        self._no_record = np.empty((0, STATE_SIZE))

    @property
    def n_params(self) -> int:
        """Length of the flat policy vector: action dims x policy features."""
        return self.action_dim * self.policy_spec.n_features

    def tracking_error(self, baseline_return: float) -> float:
        """Mean image distance over an episode with this baseline return (eq. 8 inverted)."""
        return -baseline_return / (100.0 * self.max_steps)

    def run(self, theta: np.ndarray, *, record: bool = False) -> VSEpisodeOutcome:
        """One episode of a = clip(Theta f(s), -1, 1) from home; Theta flat or (n_act, n_feat)."""
        theta = np.ascontiguousarray(theta, dtype=np.float64)
        if theta.size != self.n_params:
            raise SoaprlError(
                f"policy weights have {theta.size} entries, expected {self.action_dim} x "
                f"{self.policy_spec.n_features} = {self.n_params}"
            )
        theta = theta.reshape(self.action_dim, self.policy_spec.n_features)
        out = np.empty((self.max_steps, STATE_SIZE)) if record else self._no_record
        env = self.env
        base, learned = visual_servo_episode(
            env.home_q, env.param_array, env.path, env.active, theta,
            *self._p, self.policy_spec.normalized,
            self._w, *self._r, self._r_norm,
            self.max_steps, out,
        )
        learned = float(learned) + (self.return_offset if self.reward is not None else 0.0)
        return VSEpisodeOutcome(float(base), learned, out.copy() if record else None)


class VisualServoSearchRollout:
    """The `Rollout` RL uses on the arm: a parameterization's
    parameters in, an `EpisodeOutcome` out.

    ``optimize`` says which return the search maximizes: the learned ``reward``'s (True) or
    eq. 8's (False, the baseline; a ``reward`` given then is only measured alongside).
    """

    def __init__(
        self,
        env_options: Mapping[str, Any] | None = None,
        reward: LinearReward | None = None,
        *,
        policy: str = "p",
        optimize: bool | None = None,
    ) -> None:
        self.rollout = VisualServoRollout(env_options, policy_spec=policy_features(policy), reward=reward)
        self.param = policy_parameterization(policy, self.rollout.action_dim)
        self.optimize = reward is not None if optimize is None else bool(optimize)
        if self.optimize and reward is None:
            raise SoaprlError("optimize=True needs a learned reward")
        self.scored = reward is not None

    @property
    def n_params(self) -> int:
        """Length of the parameterization's parameter vector."""
        return self.param.n_params

    def run(self, theta: np.ndarray, *, record: bool = False) -> EpisodeOutcome:
        """One episode from home of the policy the parameters ``theta`` define."""
        out = self.rollout.run(self.param.weights(theta), record=record)
        return EpisodeOutcome(
            steps=self.rollout.max_steps,
            ret=out.learned_return if self.optimize else out.baseline_return,
            terminated=False,
            env_return=out.baseline_return,
            states=out.states,
            measured_return=out.learned_return if self.scored else None,
        )


def make_visual_servo_rollout(
    env_options: Mapping[str, Any] | None = None,
    reward: LinearReward | None = None,
    max_steps: int | None = None,
    policy: str = "p",
) -> VisualServoSearchRollout:
    """The task's `RolloutFactory` (the 4-gain transfer policy by default)."""
    options = dict(env_options or {})
    if max_steps is not None:
        options["max_steps"] = int(max_steps)
    return VisualServoSearchRollout(options, reward, policy=policy)


def reference_visual_servo_episode(
    env: VisualServoEnv, policy: LinearPolicy, reward: LinearReward | None = None
) -> VSEpisodeOutcome:
    """The plain-Python twin: ``env.reset()``, then ``policy.predict`` and ``env.step`` to the end."""
    obs, info = env.reset()
    states, base, learned = [], 0.0, 0.0
    while True:
        states.append(info["state"])
        if reward is not None:
            learned += reward(obs)
        obs, r, terminated, truncated, info = env.step(policy.predict(obs))
        base += r
        if terminated or truncated:
            break
    return VSEpisodeOutcome(base, learned, np.array(states))


def _seed_sequence(seed: int | Sequence[int]) -> np.random.SeedSequence:
    entropy = [int(seed)] if isinstance(seed, int | np.integer) else [int(s) for s in seed]
    if any(s < 0 for s in entropy):
        raise SoaprlError(f"seeds must be >= 0, got {list(entropy)}")
    return np.random.SeedSequence(entropy)


def train_visual_servo_run(
    reward: LinearReward | None,
    env_options: Mapping[str, Any] | None = None,
    episodes: int = 100,
    seed: int | Sequence[int] = 0,
    method: str = "power",
    *,
    policy: str = "grid",
    search_options: Mapping[str, Any] | None = None,
    theta0: np.ndarray | None = None,
    measure: LinearReward | None = None,
    roll_out_start: bool | None = None,
    eval_every: int = 10,
) -> dict[str, Any]:
    """One RL run on the visual-servoing env; JSON-ready per-episode curves.

    ``reward=None`` optimizes the baseline (eq. 8); a learned reward is optimized otherwise.
    ``env_options`` default to the transfer env (A1 + A4 locked, A3 + A6 active). ``policy``
    names the parameterization the search explores (`VS_POLICIES`: ``grid``, the
    teaching features with every weight free; ``p`` / ``pd``, proportional (-derivative) gains on
    tanh of the image error). The search starts from ``theta0`` (that parameterization's
    parameters; default zeros, the arm holds still) with the task-tuned options
    ``VS_SEARCH_OPTIONS[policy][method]`` updated by ``search_options``. ``measure`` is a learned
    reward to also score a baseline-driven run by (``reward=None`` only; a learned-reward run is
    scored by its own reward). With ``roll_out_start`` (None: `VS_ROLL_OUT_START`) the
    first episode rolls out the start itself, without exploration, and the search is told its
    return like any other: the search then knows what the start earns, and samples that do worse
    (a gain of the wrong sign loses the target) cannot pull its mean away from it.

    Returns ``baseline_returns`` (eq. 8, every episode), ``returns`` (under the optimized
    reward), ``learned_returns`` (under the learned/measured reward, or None),
    ``final_baseline_return`` and ``final_tracking_error`` (the search mean without
    exploration, after the last episode), ``final_params`` (that mean), the settings, the
    search's diagnostics and the wall time.
    """
    if episodes < 1:
        raise SoaprlError(f"episodes must be >= 1, got {episodes}")
    if policy not in VS_SEARCH_OPTIONS:
        raise SoaprlError(f"unknown visual-servo policy {policy!r}; choose from {', '.join(VS_POLICIES)}")
    if method not in VS_SEARCH_OPTIONS[policy]:
        choices = ", ".join(VS_SEARCH_OPTIONS[policy])
        raise SoaprlError(f"unknown search method {method!r}; choose from {choices}")
    if reward is not None and measure is not None:
        raise SoaprlError("measure scores a baseline run; a learned-reward run is scored by its reward")
    t0 = time.perf_counter()
    scored = reward if reward is not None else measure
    rollout = VisualServoSearchRollout(env_options, scored, policy=policy, optimize=reward is not None)
    param = rollout.param
    options = {**VS_SEARCH_OPTIONS[policy][method], **dict(search_options or {})}
    start = np.zeros(param.n_params) if theta0 is None else np.asarray(theta0, dtype=np.float64)
    if start.size != param.n_params:
        raise SoaprlError(f"theta0 has {start.size} entries, the {policy} policy {param.n_params}")
    search = make_search(method, start.reshape(-1), options)
    rng = np.random.default_rng(_seed_sequence(seed))
    anchor = VS_ROLL_OUT_START[policy] if roll_out_start is None else bool(roll_out_start)
    curves = run_policy_search(rollout, search, episodes, rng, eval_every=eval_every,
                               roll_out_start=anchor)
    base_returns = curves.env_returns.tolist()
    returns = curves.returns.tolist()
    learned_returns = None if curves.measured_returns is None else curves.measured_returns.tolist()
    final_base = float(curves.eval_env_returns[-1])
    return {
        "baseline_returns": base_returns,
        "returns": returns,
        "learned_returns": learned_returns,
        "eval_episodes": curves.eval_episodes.tolist(),
        "eval_baseline_returns": curves.eval_env_returns.tolist(),
        "final_baseline_return": final_base,
        "final_tracking_error": rollout.rollout.tracking_error(final_base),
        "final_params": [float(v) for v in search.mean],
        "reward": "baseline" if reward is None else reward.method,
        "env_options": {k: list(v) if isinstance(v, tuple) else v
                        for k, v in rollout.rollout.env_options.items()},
        "episodes": int(episodes),
        "method": method,
        "policy": policy,
        "n_params": int(param.n_params),
        "roll_out_start": anchor,
        "search_options": options,
        "search": search.state(),
        "seconds": time.perf_counter() - t0,
    }


__all__ = [
    "VS_POLICIES",
    "VisualServoSearchRollout",
    "make_visual_servo_rollout",
    "VS_ROLL_OUT_START",
    "VS_SEARCH_OPTIONS",
    "VSEpisodeOutcome",
    "VSPolicyParameterization",
    "VisualServoRollout",
    "gain_basis",
    "gain_features",
    "policy_features",
    "policy_parameterization",
    "reference_visual_servo_episode",
    "train_visual_servo_run",
    "visual_servo_episode",
]
