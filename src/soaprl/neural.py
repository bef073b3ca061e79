"""A neural policy taught by corrections: D-COACH (Perez-Dattari, Celemin, Ruiz-del-Solar and
Kober 2019, "Continuous control for high-dimensional state spaces: an interactive learning
approach").

The policy is a small MLP a(s) = tanh(net(s)) in the policy's [-1, 1] action units, over the
raw state (no feature grid, so its size does not grow with the state's dimension). A
correction h at state s gives the target a(s) + e h (e, the error magnitude, in action
units; clipped to [-1, 1]); the net takes one gradient step on (s, target) and the pair joins a
replay buffer, from which a minibatch is replayed every ``replay_every`` steps so old
corrections are not forgotten. `DCoach` has the teaching loop's learner interface (the same
as `soaprl.coach.Coach`: ``start_episode``, ``step``, ``psi``, ``stall_warning``) and
`MLPPolicy` the policy's (``spec(state)`` gives what ``act_features`` takes, ``theta`` the
weights), so window, browser and simulated teachers teach it through the same loop.

A session stores the MLP as its flattened float64 parameters in the episodes' ``theta`` column
and the architecture in its metadata (``policy_arch``): no pickle, no schema change. The
optimizer's moments are not stored: a resumed session restarts them.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError

POLICY_KIND = "mlp"


def _torch() -> Any:
    try:
        import torch
    except ImportError:
        raise SoaprlError("the neural policy needs torch: pip install 'soaprl[neural]'") from None
    torch.set_num_threads(1)  # small nets: threads cost more than they give, and stay deterministic
    return torch


@dataclass(frozen=True)
class MLPArch:
    """The MLP's shape: state in, ``hidden`` layers, one output per action dimension (tanh)."""

    state_size: int
    """Entries of the state the net reads."""
    action_dim: int
    """Action dimensions."""
    hidden: tuple[int, ...] = (64, 64)
    """Width of each hidden layer."""
    activation: str = "relu"
    """Hidden activation: ``relu`` or ``tanh``."""

    def __post_init__(self) -> None:
        if self.state_size < 1 or self.action_dim < 1 or not self.hidden or min(self.hidden) < 1:
            raise SoaprlError(f"MLP: state_size, action_dim and hidden widths must be >= 1, got {self}")
        if self.activation not in ("relu", "tanh"):
            raise SoaprlError(f"MLP: activation must be relu or tanh, got {self.activation!r}")

    @property
    def sizes(self) -> tuple[int, ...]:
        """Layer widths from input to output."""
        return (self.state_size, *self.hidden, self.action_dim)

    @property
    def n_params(self) -> int:
        """Number of parameters (weights and biases)."""
        s = self.sizes
        return int(sum(s[i] * s[i + 1] + s[i + 1] for i in range(len(s) - 1)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (a session's ``policy_arch``)."""
        return {"kind": POLICY_KIND, **asdict(self), "hidden": list(self.hidden)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MLPArch:
        """Inverse of `to_dict`."""
        try:
            if data.get("kind") != POLICY_KIND:
                raise SoaprlError(f"unknown policy kind {data.get('kind')!r}")
            return cls(int(data["state_size"]), int(data["action_dim"]),
                       tuple(int(h) for h in data["hidden"]), str(data.get("activation", "relu")))
        except (KeyError, TypeError, ValueError) as exc:
            raise SoaprlError(f"malformed policy architecture: {exc}") from None


class StateInput:
    """What the teaching loop asks a policy for at each step (its ``spec(state)``): the state."""

    def __init__(self, state_size: int) -> None:
        self.state_size = state_size
        self.n_features = state_size

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """The state as float64."""
        return np.asarray(state, dtype=np.float64).reshape(-1)


class MLPPolicy:
    """a(s) = tanh(net(s)), float64 torch on the CPU; ``theta`` is the flattened parameters."""

    low = -1.0
    high = 1.0

    def __init__(self, arch: MLPArch, theta: np.ndarray | None = None, *, seed: int = 0) -> None:
        torch = _torch()
        self.arch = arch
        self.spec = StateInput(arch.state_size)
        gen = torch.Generator().manual_seed(int(seed))
        layers: list[Any] = []
        sizes = arch.sizes
        act = torch.nn.ReLU if arch.activation == "relu" else torch.nn.Tanh
        for i in range(len(sizes) - 1):
            lin = torch.nn.Linear(sizes[i], sizes[i + 1], dtype=torch.float64)
            bound = 1.0 / np.sqrt(sizes[i])
            with torch.no_grad():
                lin.weight.uniform_(-bound, bound, generator=gen)
                lin.bias.uniform_(-bound, bound, generator=gen)
                if i == len(sizes) - 2:  # start near a = 0, as the linear policy does
                    lin.weight.mul_(0.01)
                    lin.bias.zero_()
            layers.append(lin)
            if i < len(sizes) - 2:
                layers.append(act())
        self.net = torch.nn.Sequential(*layers)
        if theta is not None:
            self.theta = theta

    @property
    def action_dim(self) -> int:
        """Number of action dimensions."""
        return self.arch.action_dim

    @property
    def theta(self) -> np.ndarray:
        """The flattened parameters (float64, a copy), in the order of ``net.parameters()``."""
        torch = _torch()
        with torch.no_grad():
            flat = torch.cat([p.reshape(-1) for p in self.net.parameters()])
        return flat.numpy().astype(np.float64).copy().reshape(1, -1)

    @theta.setter
    def theta(self, value: np.ndarray) -> None:
        torch = _torch()
        flat = np.asarray(value, dtype=np.float64).reshape(-1)
        if flat.size != self.arch.n_params or not np.all(np.isfinite(flat)):
            raise SoaprlError(f"the MLP has {self.arch.n_params} parameters, got {flat.size} "
                              "(or not finite)")
        start = 0
        with torch.no_grad():
            for p in self.net.parameters():
                n = p.numel()
                p.copy_(torch.from_numpy(flat[start:start + n].reshape(p.shape)))
                start += n

    def forward(self, states: Any) -> Any:
        """tanh(net(states)) as a torch tensor (with gradients)."""
        return _torch().tanh(self.net(states))

    def act_features(self, f: np.ndarray) -> np.ndarray:
        """Action for the state ``f`` (what ``spec`` returned)."""
        torch = _torch()
        with torch.no_grad():
            return self.forward(torch.from_numpy(np.asarray(f, dtype=np.float64))).numpy().copy()

    def predict(self, state: np.ndarray) -> np.ndarray:
        """Action for ``state``, shape (action_dim,)."""
        return self.act_features(self.spec(state))

    def copy(self) -> MLPPolicy:
        """An independent copy."""
        return MLPPolicy(self.arch, self.theta)


@dataclass(frozen=True)
class DCoachConfig:
    """D-COACH's settings (the paper's choices where it gives them)."""

    error_magnitude: float = 0.3
    """e: a correction's target is a(s) + e h, in action units."""
    learning_rate: float = 0.003
    """Adam's step size."""
    buffer_size: int = 2000
    """Corrections kept for replay (the oldest go first)."""
    batch_size: int = 32
    """Pairs per replayed minibatch."""
    replay_every: int = 10
    """Steps between two replayed minibatches (once the buffer holds a correction)."""
    seed: int = 0
    """Seed of the net's initial weights and of the replay's sampling."""
    credit_delays: tuple[int, ...] = (0,)
    """Steps back whose state a correction is credited to (0: the state on show)."""

    def __post_init__(self) -> None:
        if not (self.error_magnitude > 0 and self.learning_rate > 0 and self.buffer_size >= 1
                and self.batch_size >= 1 and self.replay_every >= 1):
            raise SoaprlError("D-COACH needs error_magnitude, learning_rate > 0 and buffer_size, "
                              "batch_size, replay_every >= 1")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (a session's ``coach_resolved``)."""
        return {"learner": "d-coach", **asdict(self), "credit_delays": list(self.credit_delays)}


class DCoach:
    """The D-COACH learner: one gradient step per correction, replay every few steps."""

    def __init__(self, policy: MLPPolicy, config: DCoachConfig) -> None:
        torch = _torch()
        self.policy = policy
        self.config = config
        self.psi = np.zeros((policy.action_dim, 1))  # no human-feedback model (the session's column)
        self._opt = torch.optim.Adam(policy.net.parameters(), lr=config.learning_rate)
        self._buffer: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=config.buffer_size)
        self._rng = np.random.default_rng([config.seed, 1])
        self._history: deque[np.ndarray] = deque(maxlen=max(config.credit_delays) + 1 + 250)
        self._steps = 0

    def start_episode(self) -> None:
        """Forget the previous episode's states (the buffer stays)."""
        self._history.clear()

    def _fit(self, states: np.ndarray, targets: np.ndarray) -> None:
        torch = _torch()
        x, y = torch.from_numpy(states), torch.from_numpy(targets)
        self._opt.zero_grad()
        loss = ((self.policy.forward(x) - y) ** 2).mean()
        loss.backward()
        self._opt.step()

    def step(self, features: np.ndarray, h: np.ndarray, lag: int = 0) -> bool:
        """Remember this step's state and learn from correction ``h``; True if it corrected."""
        self._history.append(np.asarray(features, dtype=np.float64))
        self._steps += 1
        h = np.asarray(h, dtype=np.float64).reshape(-1)
        corrected = bool(np.any(h))
        if corrected:
            back = min(max(int(lag), 0) + self.config.credit_delays[0], len(self._history) - 1)
            s = self._history[-1 - back]
            a = self.policy.act_features(s)
            target = np.clip(a + self.config.error_magnitude * h, -1.0, 1.0)
            self._fit(s[None, :], target[None, :])
            self._buffer.append((s, target))
        if self._buffer and self._steps % self.config.replay_every == 0:
            idx = self._rng.integers(0, len(self._buffer), size=min(self.config.batch_size,
                                                                      len(self._buffer)))
            batch = [self._buffer[i] for i in idx]
            self._fit(np.stack([b[0] for b in batch]), np.stack([b[1] for b in batch]))
        return corrected

    def stall_warning(self) -> str | None:
        """Never: each correction moves the net toward its target by construction."""
        return None


#: Keys of ``TeachConfig.neural`` that shape the net (the rest are `DCoachConfig`'s).
ARCH_KEYS = ("hidden", "activation")


#: What a teaching config's ``policy`` may name: COACH's linear policy or D-COACH's MLP.
POLICY_KINDS = ("linear", "mlp")


def check_policy_choice(policy: Any, neural: Any, what: str = "policy") -> dict[str, Any]:
    """``neural`` as a plain dict once ``policy`` (one of `POLICY_KINDS`) and ``neural`` (the
    MLP's ``hidden``, ``activation`` and `DCoachConfig`'s settings) are valid; a one-line
    SoaprlError otherwise, before any file exists. Needs no torch."""
    if policy not in POLICY_KINDS:
        raise SoaprlError(f"{what}: expected linear or mlp, got {policy!r}")
    neural = {} if neural is None else neural
    if not isinstance(neural, dict):
        raise SoaprlError(f"neural: expected a table of D-COACH settings, got {neural!r}")
    if neural and policy != "mlp":
        raise SoaprlError("neural: settings of the mlp policy; give policy = \"mlp\"")
    fields = set(DCoachConfig.__dataclass_fields__)
    unknown = sorted(set(neural) - fields - set(ARCH_KEYS))
    if unknown:
        raise SoaprlError(f"neural: unknown setting {unknown[0]!r}; allowed: "
                          f"{', '.join(sorted(fields | set(ARCH_KEYS)))}")
    hidden = neural.get("hidden", (64, 64))
    if (not isinstance(hidden, list | tuple) or not hidden
            or not all(isinstance(h, int) and not isinstance(h, bool) for h in hidden)):
        raise SoaprlError(f"neural: hidden must be a list of layer widths, got {hidden!r}")
    MLPArch(1, 1, tuple(hidden), str(neural.get("activation", "relu")))
    opts = {k: v for k, v in neural.items() if k not in ARCH_KEYS}
    for key, value in opts.items():
        number = (isinstance(value, int | float) and not isinstance(value, bool)) or (
            key == "credit_delays" and isinstance(value, list | tuple))
        if not number:
            raise SoaprlError(f"neural: {key} must be a number, got {value!r}")
    try:
        DCoachConfig(**{**opts, **({"credit_delays": tuple(opts["credit_delays"])}
                                   if "credit_delays" in opts else {})})
    except TypeError as exc:
        raise SoaprlError(f"bad D-COACH setting: {exc}") from None
    return dict(neural)


def mlp_policy(config: Any, state_size: int, action_dim: int, theta: np.ndarray | None = None
               ) -> MLPPolicy:
    """The MLP a teaching config asks for (``config.neural``), fresh (seeded) or with ``theta``."""
    opts = dict(config.neural)
    arch = MLPArch(state_size, action_dim, tuple(opts.get("hidden", (64, 64))),
                   str(opts.get("activation", "relu")))
    return MLPPolicy(arch, theta, seed=int(opts.get("seed", config.seed)))


def dcoach(policy: MLPPolicy, config: Any) -> DCoach:
    """D-COACH with a teaching config's settings (``config.neural`` beside `ARCH_KEYS`)."""
    opts = {k: v for k, v in dict(config.neural).items() if k not in ARCH_KEYS}
    opts.setdefault("seed", config.seed)
    if "credit_delays" in opts:
        opts["credit_delays"] = tuple(opts["credit_delays"])
    try:
        return DCoach(policy, DCoachConfig(**opts))
    except TypeError as exc:
        raise SoaprlError(f"bad D-COACH setting: {exc}") from None
