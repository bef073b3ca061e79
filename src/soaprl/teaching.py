"""Algorithm 3 (SOAP): COACH episodes, a preference after each, the reward update, green light.

The policy learns online from every correction (COACH); after each episode from the second
on, the teacher says whether it was better or worse than the previous one and the reward
weights move by w <- w + alpha (Phi(zeta_j) - Phi(zeta_{j-1})) p_j (eq. 5). Every finished
episode is committed to the session file before the next one starts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.coach import Coach, CoachConfig
from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.objectives.soap import soap_update
from soaprl.policy import LinearPolicy
from soaprl.store.sessions import SessionWriter, read_session
from soaprl.task import Task, get_task
from soaprl.teachers.base import Teacher, TeachingStopped, preset
from soaprl.trajectory import Episode, Session


@dataclass(frozen=True)
class TeachConfig:
    """One teaching run (Algorithm 3)."""

    task: str = "cartpole"
    """Task name."""
    teacher: str = "noisy"
    """Simulated teacher preset (oracle, noisy, human-like) or ``keyboard``."""
    seed: int = 0
    """Seed of the teacher's noise (the env start state is fixed)."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """Options of the task's env (e.g. ``init_state``); task defaults fill the rest."""
    max_episodes: int = 100
    """Stop after this many episodes even without the green light."""
    soap_alpha: float = 1.0
    """alpha of eq. 5."""
    coach: CoachConfig = field(default_factory=CoachConfig)
    """COACH settings."""
    noise_overrides: dict[str, Any] = field(default_factory=dict)
    """Overrides of the teacher preset's noise knobs."""
    criterion: str | None = None
    """What a simulated teacher's preferences compare: one of the task teacher's criteria
    (the cart-pole's: ``steps``, ``steady``); None: the teacher's default."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TeachConfig:
        """Inverse of :meth:`to_dict`."""
        return cls(**{**data, "coach": CoachConfig.from_dict(data.get("coach", {}))})


@dataclass(frozen=True)
class TeachResult:
    """What a teaching run produced."""

    session: Session
    """The recorded session, as read back from its file."""
    reward: LinearReward
    """The SOAP reward after the last episode."""
    policy: LinearPolicy
    """The taught policy."""
    solved: bool
    """The teacher was satisfied with the last episode (not merely out of episodes)."""
    stopped: TeachingStopped | None = None
    """Why the teacher ended the session early (it can be resumed), or None."""


EpisodeCallback = Callable[[Episode, np.ndarray], None]


def run_episode(
    env: Any,
    policy: LinearPolicy,
    coach: Coach | None,
    teacher: Teacher | None,
    index: int,
) -> Episode:
    """One COACH episode (Algorithm 2): act, get corrections, update the policy online."""
    obs, info = env.reset()
    obs = np.asarray(obs, dtype=np.float64)
    if teacher is not None:
        teacher.start_episode(index, obs)
    if coach is not None:
        coach.start_episode()
    states, actions, hs = [], [], []
    total = 0.0
    terminated = False
    no_h = np.zeros(policy.action_dim, dtype=np.int8)
    while True:
        if not np.all(np.isfinite(obs)):
            raise SoaprlError(f"episode {index}: the env produced a non-finite state {obs.tolist()}")
        f = policy.spec(obs)
        action = policy.act_features(f)
        h = no_h if teacher is None else np.asarray(teacher.correction(info.get("state", obs), action))
        states.append(obs)
        actions.append(action)
        hs.append(h.astype(np.int8))
        if coach is not None:
            coach.step(f, h)
        obs, reward, terminated, truncated, info = env.step(action)
        obs = np.asarray(obs, dtype=np.float64)
        total += float(reward)
        if terminated or truncated:
            break
    return Episode(
        index=index,
        states=np.array(states),
        actions=np.array(actions),
        corrections=np.array(hs, dtype=np.int8),
        baseline_return=total,
        terminated=bool(terminated),
    )


def _session_meta(
    config: TeachConfig, task: Task, w_init: np.ndarray, action_dim: int, extra: dict
) -> dict:
    return {
        **task.identity(),  # task and task_hash: a session of an edited task file is refused
        "task_file": task.source if task.source_hash is not None else None,
        "config": config.to_dict(),
        "seed": config.seed,
        "teacher": config.teacher,
        "soap_alpha": config.soap_alpha,
        "w_init": w_init.tolist(),
        "policy_features": task.policy_features().to_dict(),
        "reward_features": task.reward_features().to_dict(),
        "state_size": task.policy_features().state_size,
        "action_dim": action_dim,
        **extra,
    }


def teach(
    config: TeachConfig,
    session_path: str | Path,
    *,
    teacher: Teacher | None = None,
    init_reward: LinearReward | None = None,
    init_policy: Session | None = None,
    resume: bool = False,
    on_episode: EpisodeCallback | None = None,
    max_episodes: int | None = None,
) -> TeachResult:
    """Run Algorithm 3 until the green light, recording into ``session_path``.

    ``teacher`` overrides the simulated preset named in the config (a person at a keyboard).
    ``init_reward`` gives w_1 (the paper's second run); ``init_policy`` starts the policy and
    the human model from an earlier session's; ``resume`` continues ``session_path`` itself,
    with the session's own config except ``max_episodes`` when given (the new budget is
    recorded in the session's meta, under ``resumes``).
    """
    session_path = Path(session_path)
    previous: Episode | None = None
    if resume:
        done = read_session(session_path)
        config = TeachConfig.from_dict(done.config["config"])
        if done.episodes and done.episodes[-1].green_light:
            if len(done.episodes) >= config.max_episodes:  # a used-up budget, not the teacher
                raise SoaprlError(f"{session_path}: the session finished when it used its budget of "
                                  f"{config.max_episodes} episodes; to teach on, start a new session "
                                  f"from it with --init-policy {session_path}")
            raise SoaprlError(f"{session_path}: the session already finished (green light given)")
        changed = {}
        if max_episodes is not None and max_episodes != config.max_episodes:
            if max_episodes <= len(done.episodes):
                raise SoaprlError(f"{session_path}: the session has {len(done.episodes)} episodes; "
                                  f"--max-episodes {max_episodes} leaves none to teach")
            changed["max_episodes"] = [config.max_episodes, max_episodes]
            config = replace(config, max_episodes=max_episodes)
    task = get_task(config.task)
    if resume:
        task.check_identity(done.config, str(session_path))
    # A teacher that watches the env it teaches (the keyboard window drawing the live frame)
    # brings that env; everyone else gets one made here.
    env = getattr(teacher, "env", None) if teacher is not None else None
    if env is None:
        env = task.make_env(**{**task.default_env_options, **config.env_options})
    policy_spec, reward_spec = task.policy_features(), task.reward_features()
    # The env decides the action size: a task's env options may change the active joints.
    action_dim = int(np.prod(env.action_space.shape))
    policy = LinearPolicy(policy_spec, action_dim=action_dim)
    psi = None
    w = np.zeros(reward_spec.n_features)
    if init_reward is not None:
        init_reward.check_task(task.name, reward_spec, task_hash=task.source_hash)
        w = init_reward.w.copy()
    if init_policy is not None:
        if init_policy.task != task.name or init_policy.policy_theta is None:
            raise SoaprlError("--init-policy needs a finished session of the same task")
        task.check_identity(init_policy.config, "--init-policy")
        policy = LinearPolicy(policy_spec, init_policy.policy_theta.copy())
        if policy.action_dim != action_dim:
            raise SoaprlError(
                f"--init-policy has {policy.action_dim} action dims, this env has {action_dim}"
            )
        psi = init_policy.psi
    episodes: list[Episode] = []
    if resume:
        if done.episodes:
            policy = LinearPolicy(policy_spec, done.policy_theta.copy())
            psi = done.psi
            w = done.weights[-1].copy()
            previous = done.episodes[-1]
        else:
            w = done.w_init.copy()
        episodes = list(done.episodes)
    noise = None
    if teacher is None:
        chosen = {} if config.criterion is None else {"criterion": config.criterion}
        noise = preset(config.teacher, dt=task.dt, max_episodes=config.max_episodes,
                       **chosen, **config.noise_overrides)
        # Resuming reseeds from (seed, episodes done) so the rest is reproducible too.
        rng = np.random.default_rng([config.seed, len(episodes)])
        teacher = task.make_teacher(noise, rng, env)
    # A person reacts late; an anticipating simulated teacher corrects the present state.
    reacts_late = noise is None or noise.corrections_lag
    coach = Coach(policy, config.coach.resolved(task.dt, reacts_late), psi)
    if resume:
        writer = SessionWriter.append_to(session_path)
        if changed:
            # Recorded, so the file says what the rest of it was taught under.
            writer.record_meta("config", config.to_dict())
            writer.record_meta("resumes", [*done.config.get("resumes", []),
                                           {"episodes_done": len(done.episodes), "changed": changed}])
    else:
        extra = {"init_reward": init_reward.sessions if init_reward else None,
                 "init_policy": init_policy.content_hash if init_policy else None,
                 "coach_resolved": coach.config.to_dict()}
        writer = SessionWriter.create(session_path, _session_meta(config, task, w, action_dim, extra))
    stopped: TeachingStopped | None = None
    theta_start = policy.theta.copy()
    try:
        while len(episodes) < config.max_episodes:
            index = writer.next_index
            _tell_reward(teacher, w)
            try:
                ep = run_episode(env, policy, coach, teacher, index)
                pref = 0 if previous is None else int(teacher.preference(ep, previous))
            except TeachingStopped as exc:
                # Esc: the episode in progress is dropped, every finished one is on disk.
                stopped = exc
                break
            if previous is not None:
                if pref not in (-1, 0, 1):
                    raise SoaprlError(f"a preference must be -1, 0 or +1, got {pref}")
                w = soap_update(
                    w,
                    reward_spec.summed(previous.states),
                    reward_spec.summed(ep.states),
                    pref,
                    config.soap_alpha,
                )
            ep = replace(ep, preference=pref, extra=_episode_extras(task, ep))
            green = bool(teacher.green_light([*episodes, ep])) or index + 1 >= config.max_episodes
            ep = replace(ep, green_light=green)
            writer.append(ep, w, policy.theta, coach.psi)
            episodes.append(ep)
            previous = ep
            if on_episode is not None:
                on_episode(ep, w)
            if green:
                break
    except BaseException:
        writer.close(discard_empty=True)  # a new session that recorded nothing is not left
        raise
    writer.close()
    session = read_session(session_path)
    if stopped is not None:
        # COACH already moved the policy during the dropped episode: return what was saved.
        theta = session.policy_theta if session.episodes else theta_start
        policy = LinearPolicy(policy_spec, theta.copy())
    reward = LinearReward(
        spec=reward_spec,
        w=w,
        task=task.name,
        task_hash=task.source_hash,
        method="soap",
        sessions=[*(init_reward.sessions if init_reward else []), session.content_hash],
        config={"soap_alpha": config.soap_alpha, "teach": config.to_dict()},
    )
    last = session.episodes[-1] if session.episodes else None
    satisfied = getattr(teacher, "satisfied", None)
    if last is None:
        solved = False
    elif satisfied is not None:
        solved = bool(satisfied(last))
    else:  # a person: the green light is the verdict
        solved = last.green_light
    return TeachResult(session=session, reward=reward, policy=policy, solved=solved,
                       stopped=stopped)


def _tell_reward(teacher: Teacher, w: np.ndarray) -> None:
    # A person's window shows r(s) = w . phi(s) live; simulated teachers have no use for it.
    hook = getattr(teacher, "set_reward_weights", None)
    if hook is not None:
        hook(w)


def _episode_extras(task: Task, episode: Episode) -> dict:
    return dict(task.episode_extras(episode)) if task.episode_extras is not None else {}
