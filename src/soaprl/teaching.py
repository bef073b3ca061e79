"""Algorithm 3 (SOAP): COACH episodes, a preference after each, the reward update, green light.

The policy learns online from every correction (COACH); after each episode from the second
on, the teacher says whether it was better or worse than the previous one and the reward
weights move by w <- w + alpha (Phi(zeta_j) - Phi(zeta_{j-1})) p_j (eq. 5). Every episode
is committed to the session file when its steps end, and each answer to it (the preference,
the green light) when it is given: a teacher who leaves at a question loses no finished
episode, and resuming asks that question first.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.coach import Coach, CoachConfig
from soaprl.errors import SoaprlError
from soaprl.objectives.absorbing import episode_phi, split_weights
from soaprl.objectives.early_end import early_end_check
from soaprl.objectives.reward import LinearReward, check_absorbing_spec
from soaprl.objectives.soap import check_update, green_light_update, soap_update
from soaprl.policy import LinearPolicy
from soaprl.store.sessions import SessionWriter, read_pending, read_session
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
    coach: CoachConfig | None = None
    """COACH settings (None: the task's, `Task.coach`)."""
    noise_overrides: dict[str, Any] = field(default_factory=dict)
    """Overrides of the teacher preset's noise knobs."""
    criterion: str | None = None
    """What a simulated teacher's preferences compare: one of the task teacher's criteria
    (the cart-pole's: ``steps``, ``steady``); None: the teacher's default."""
    absorbing: bool | None = None
    """Absorbing end of episode in SOAP's Phi (None: the task's ``absorbing`` setting)."""
    soap_update: str | None = None
    """SOAP's step, ``paper`` or ``bounded`` (None: the task's ``soap_update``)."""
    soap_green_light: bool | None = None
    """At the green light, prefer the approved episode to every earlier one (None: the task's)."""
    policy: str = "linear"
    """``linear`` (COACH on the task's RBF features) or ``mlp`` (D-COACH on a neural policy over
    the raw state, `soaprl.neural`)."""
    neural: dict[str, Any] = field(default_factory=dict)
    """``mlp`` only: ``hidden``, ``activation`` (`soaprl.neural.MLPArch`) and D-COACH's settings
    (`soaprl.neural.DCoachConfig`)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TeachConfig:
        """Inverse of `to_dict`."""
        coach = data.get("coach", {})
        return cls(**{**data, "coach": None if coach is None else CoachConfig.from_dict(coach)})


@dataclass(frozen=True)
class AloneCheck:
    """The policy's teacher-free rollouts (`check_alone`): where each started, its length,
    return and verdict."""

    starts: tuple[str, ...]
    """``start`` (the teaching env's own start) or ``seed N`` (a reset seed)."""
    lengths: tuple[int, ...]
    """Steps of each rollout."""
    returns: tuple[float, ...]
    """The env's return of each rollout."""
    solved: tuple[bool, ...]
    """The task's success test on each rollout."""

    @property
    def all_solved(self) -> bool:
        """Every rollout did the task."""
        return all(self.solved)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (``teach --json``'s ``alone``)."""
        return {"starts": list(self.starts), "lengths": list(self.lengths),
                "returns": list(self.returns), "solved": list(self.solved),
                "n_solved": int(sum(self.solved)), "all_solved": self.all_solved}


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
    warnings: tuple[str, ...] = ()
    """One-line ``warning:`` messages about the run (e.g. COACH's corrections stalled)."""
    alone: AloneCheck | None = None
    """The final policy's teacher-free rollouts (`check_alone`), or None."""


EpisodeCallback = Callable[[Episode, np.ndarray], None]


class EpisodeRun:
    """One COACH episode (Algorithm 2) step by step: act, take a correction, update online.

    `begin` resets the env and shows the first state; each `step` takes the
    correction h for the state on show (whoever gave it: a simulated teacher, keys in a
    window or in a browser), updates the policy and steps the env, until it returns True;
    `episode` is the finished episode. `run_episode` and
    `TeachingSession` both run episodes through it.
    """

    def __init__(self, env: Any, policy: LinearPolicy, coach: Coach | None, index: int) -> None:
        self.env = env
        self.policy = policy
        self.coach = coach
        self.index = index
        self.t = 0
        self.done = False
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._hs: list[np.ndarray] = []
        self._total = 0.0
        self._terminated = False

    def begin(self) -> np.ndarray:
        """Reset the env; the observation of the first step."""
        obs, info = self.env.reset()
        if self.coach is not None:
            self.coach.start_episode()
        self._show(np.asarray(obs, dtype=np.float64), info)
        return self.obs

    def _show(self, obs: np.ndarray, info: dict) -> None:
        if not np.all(np.isfinite(obs)):
            raise SoaprlError(f"episode {self.index}: the env produced a non-finite state {obs.tolist()}")
        self.obs = obs
        # The full state on show (what a teacher judges and a window draws), and the action
        # about to be taken in it.
        self.state = np.asarray(info.get("state", obs))
        self._f = self.policy.spec(obs)
        self.action = self.policy.act_features(self._f)

    def step(self, h: np.ndarray | None = None, lag: int = 0) -> bool:
        """Apply correction ``h`` (None: none) to the step on show, then step; True at the end.

        ``lag``: the correction was given on the frame of ``lag`` steps ago (see
        `soaprl.coach.Coach.step`); it is recorded at this step, where it acted.
        """
        if self.done:
            raise SoaprlError(f"episode {self.index} is over; begin the next one")
        no_h = np.zeros(self.policy.action_dim, dtype=np.int8)
        h = no_h if h is None else np.asarray(h)
        self._states.append(self.obs)
        self._actions.append(self.action)
        self._hs.append(h.astype(np.int8))
        if self.coach is not None:
            self.coach.step(self._f, h, lag)
        obs, reward, terminated, truncated, info = self.env.step(self.action)
        self._total += float(reward)
        self.t += 1
        if terminated or truncated:
            self.done = True
            self._terminated = bool(terminated)
        else:
            self._show(np.asarray(obs, dtype=np.float64), info)
        return self.done

    def episode(self) -> Episode:
        """The finished episode (no preference or green light yet)."""
        if not self.done:
            raise SoaprlError(f"episode {self.index} is still running")
        return Episode(
            index=self.index,
            states=np.array(self._states),
            actions=np.array(self._actions),
            corrections=np.array(self._hs, dtype=np.int8),
            baseline_return=self._total,
            terminated=self._terminated,
        )


def run_episode(
    env: Any,
    policy: LinearPolicy,
    coach: Coach | None,
    teacher: Teacher | None,
    index: int,
) -> Episode:
    """One COACH episode (Algorithm 2) with ``teacher`` correcting every step (None: no one)."""
    run = EpisodeRun(env, policy, coach, index)
    obs = run.begin()
    if teacher is not None:
        teacher.start_episode(index, obs)
    while True:
        h = None if teacher is None else teacher.correction(run.state, run.action)
        if run.step(h):
            return run.episode()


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


class TeachingSession:
    """Algorithm 3 step by step: the one teaching loop, whoever drives it.

    The blocking `teach` drives it with a `Teacher` (a
    simulated one or the pygame window); the study server drives it from a browser's keys.
    Per episode: `begin_episode`, `step` with each step's correction until it
    returns True, `episode` (the finished episode, to judge), `end_episode` with
    the preference (the SOAP update), `commit` with the green light (one transaction in
    the session file). `abandon` drops an episode in progress (Esc, a dropped
    connection); `finish` closes the file and returns the [`TeachResult`][soaprl.teaching.TeachResult].

    ``simulated``: the config's preset teaches (its noise decides COACH's credit assignment;
    `simulated_teacher` builds it); False: a person, who reacts late.
    """

    def __init__(
        self,
        config: TeachConfig,
        session_path: str | Path,
        *,
        simulated: bool,
        env: Any = None,
        init_reward: LinearReward | None = None,
        init_policy: Session | None = None,
        resume: bool = False,
        max_episodes: int | None = None,
        extra_meta: dict[str, Any] | None = None,
    ) -> None:
        session_path = Path(session_path)
        self.path = session_path
        self.previous: Episode | None = None
        pending = None
        if resume:
            done = read_session(session_path)
            pending = read_pending(session_path) if done.pending is not None else None
            recorded = len(done.episodes) + (pending is not None)
            config = TeachConfig.from_dict(done.config["config"])
            if pending is None and done.episodes and done.episodes[-1].green_light:
                if len(done.episodes) >= config.max_episodes:  # a used-up budget, not the teacher
                    raise SoaprlError(f"{session_path}: the session finished when it used its budget of "
                                      f"{config.max_episodes} episodes; to teach on, start a new session "
                                      f"from it with --init-policy {session_path}")
                raise SoaprlError(f"{session_path}: the session already finished (green light given)")
            changed = {}
            if max_episodes is not None and max_episodes != config.max_episodes:
                if max_episodes <= recorded:
                    raise SoaprlError(f"{session_path}: the session has {recorded} episodes; "
                                      f"--max-episodes {max_episodes} leaves none to teach")
                changed["max_episodes"] = [config.max_episodes, max_episodes]
                config = replace(config, max_episodes=max_episodes)
        self.config = config
        task = get_task(config.task)
        self.task = task
        if resume:
            task.check_identity(done.config, str(session_path))
        if env is None:
            env = task.make_env(**{**task.default_env_options, **config.env_options})
        self.env = env
        policy_spec, reward_spec = task.policy_features(), task.reward_features()
        self.reward_spec = reward_spec
        # The env decides the action size: a task's env options may change the active joints.
        action_dim = int(np.prod(env.action_space.shape))
        state_size = int(np.prod(env.observation_space.shape))

        def make_policy(theta: np.ndarray | None) -> Any:
            # The one place a teaching session makes its policy (fresh, continued, as saved).
            if config.policy == "mlp":
                from soaprl.neural import mlp_policy

                return mlp_policy(config, state_size, action_dim, theta)
            if theta is None:
                return LinearPolicy(policy_spec, action_dim=action_dim)
            return LinearPolicy(policy_spec, np.array(theta, dtype=np.float64))

        self._make_policy = make_policy
        policy = make_policy(None)
        psi = None
        self.horizon, self.update, self.green_pairs = soap_settings(config, task)
        w = np.zeros(reward_spec.n_features + (self.horizon is not None))
        self.init_reward = init_reward
        if init_reward is not None:
            init_reward.check_task(task.name, reward_spec, task_hash=task.source_hash)
            w = init_reward.w.copy()
            if self.horizon is not None:
                w = np.append(w, init_reward.w_abs or 0.0)
        if init_policy is not None:
            if init_policy.task != task.name or init_policy.policy_theta is None:
                raise SoaprlError("--init-policy needs a finished session of the same task")
            task.check_identity(init_policy.config, "--init-policy")
            policy = make_policy(init_policy.policy_theta)
            if policy.action_dim != action_dim:
                raise SoaprlError(
                    f"--init-policy has {policy.action_dim} action dims, this env has {action_dim}"
                )
            psi = init_policy.psi
        self.episodes: list[Episode] = []
        #: The committed episode whose answers are not all given yet, and those given.
        self._pending: Episode | None = None
        self._answered: tuple[str, ...] = ()
        if resume:
            if pending is not None:  # left at a question: the models as its steps left them
                policy = make_policy(pending.theta)
                psi = pending.psi
                w = pending.w.copy()
                self._pending, self._answered = pending.episode, pending.answered
            elif done.episodes:
                policy = make_policy(done.policy_theta)
                psi = done.psi
                w = done.weights[-1].copy()
            else:
                w = done.w_init.copy()
            self.previous = done.episodes[-1] if done.episodes else None
            self.episodes = list(done.episodes)
        self.policy = policy
        self.w = w
        self.noise = None
        if simulated:
            chosen = {} if config.criterion is None else {"criterion": config.criterion}
            self.noise = preset(config.teacher, dt=task.dt, max_episodes=config.max_episodes,
                                **chosen, **config.noise_overrides)
        # A person reacts late; an anticipating simulated teacher corrects the present state.
        reacts_late = self.noise is None or self.noise.corrections_lag
        coach = config.coach if config.coach is not None else CoachConfig.for_task(task.coach)
        if config.policy == "mlp":
            from soaprl.neural import dcoach

            self.coach: Any = dcoach(policy, config)
        else:
            self.coach = Coach(policy, coach.resolved(task.dt, reacts_late), psi)
        # Built before the session file exists, so a bad teacher setting leaves no file behind;
        # seeded by (seed, episodes done) so a resumed session is reproducible too.
        self._teacher = None if self.noise is None else task.make_teacher(
            self.noise, np.random.default_rng([config.seed, len(self.episodes)]), env)
        if resume:
            self.writer = SessionWriter.append_to(session_path)
            if changed:
                # Recorded, so the file says what the rest of it was taught under.
                self.writer.record_meta("config", config.to_dict())
                self.writer.record_meta("resumes", [*done.config.get("resumes", []),
                                                    {"episodes_done": len(done.episodes),
                                                     "changed": changed}])
        else:
            extra = {"absorbing": self.horizon is not None, "horizon": self.horizon,
                     "soap_update": self.update, "soap_green_light": self.green_pairs,
                     "init_reward": init_reward.sessions if init_reward else None,
                     "init_policy": init_policy.content_hash if init_policy else None,
                     "coach_resolved": self.coach.config.to_dict(),
                     **({"policy_arch": policy.arch.to_dict()} if config.policy == "mlp" else {}),
                     **(extra_meta or {})}
            self.writer = SessionWriter.create(session_path,
                                               _session_meta(config, task, w, action_dim, extra))
        self.theta_start = policy.theta.copy()
        #: The policy as the session file last recorded it (what a stopped session returns).
        self._saved_theta = self.theta_start
        self.run: EpisodeRun | None = None
        self.green = False

    def simulated_teacher(self) -> Teacher:
        """The config's simulated teacher, seeded by (seed, episodes done) so a resumed session
        is reproducible too."""
        if self._teacher is None:
            raise SoaprlError("this teaching session is taught by a person, not a simulated teacher")
        return self._teacher

    @property
    def reward_w(self) -> np.ndarray:
        """The SOAP weights over the reward features (an absorbing end's weight aside)."""
        return self.w[:self.reward_spec.n_features]

    @property
    def finished(self) -> bool:
        """The green light was given or the episode budget is spent (every answer given)."""
        return self._pending is None and (self.green or len(self.episodes) >= self.config.max_episodes)

    @property
    def pending_question(self) -> str | None:
        """The question the committed episode awaits (``preference``, then ``green_light``), or
        None when no episode awaits an answer."""
        if self._pending is None:
            return None
        return "green_light" if "preference" in self._answered else "preference"

    def begin_episode(self) -> np.ndarray:
        """Start the next episode; the observation of its first step."""
        if self.finished:
            raise SoaprlError(f"{self.path}: the session is finished")
        if self._pending is not None:
            raise SoaprlError(f"episode {self._pending.index} awaits its {self.pending_question} answer")
        self.run = EpisodeRun(self.env, self.policy, self.coach, self.writer.next_index)
        return self.run.begin()

    def step(self, h: np.ndarray | None = None, lag: int = 0) -> bool:
        """One step of the running episode under correction ``h`` (see `EpisodeRun.step`)."""
        if self.run is None:
            raise SoaprlError("no episode is running; begin_episode first")
        return self.run.step(h, lag)

    def episode(self) -> Episode:
        """The finished episode in hand, before its answers (what the teacher judges)."""
        if self._pending is not None:
            return self._pending
        if self.run is None:
            raise SoaprlError("no episode is running")
        return self.run.episode()

    def record_steps(self, extra: dict[str, Any] | None = None) -> Episode:
        """Commit the episode whose steps just ended (one transaction), before its answers;
        ``extra`` adds JSON-ready fields to its extras (e.g. a browser's key log and pace).

        A schema 2 session (continued from an older file) keeps it until its green light and
        records it whole then, in that file's format.
        """
        if self._pending is not None:
            return self._pending
        ep = self.episode()
        ep = replace(ep, extra={**_episode_extras(self.task, ep), **(extra or {})})
        if self.writer.records_answers:
            self.writer.append_steps(ep, self.w, self.policy.theta, self.coach.psi)
            self._saved_theta = self.policy.theta.copy()
        self._pending, self._answered = ep, ()
        self.run = None
        return ep

    def end_episode(self, preference: int) -> Episode:
        """Judge the finished episode against the previous one (+1 better, -1 worse, 0 can't
        tell; ignored for the first) and move the SOAP weights (eq. 5); the answer is recorded.
        Commits the episode's steps first if `record_steps` has not."""
        ep = self.record_steps()
        if self.pending_question != "preference":
            raise SoaprlError(f"episode {ep.index} already has its preference")
        pref = 0 if self.previous is None else int(preference)
        if self.previous is not None:
            if pref not in (-1, 0, 1):
                raise SoaprlError(f"a preference must be -1, 0 or +1, got {preference}")
            self.w = soap_update(
                self.w,
                episode_phi(self.reward_spec, self.previous.states, self.horizon, self.previous.actions),
                episode_phi(self.reward_spec, ep.states, self.horizon, ep.actions),
                pref,
                self.config.soap_alpha,
                self.update,
            )
        ep = replace(ep, preference=pref)
        if self.writer.records_answers:
            self.writer.answer(ep.index, "preference", pref, self.w)
        self._pending, self._answered = ep, ("preference",)
        return ep

    def commit(self, green_light: bool) -> Episode:
        """Record the green light (the budget's last episode gets it anyway): the judged episode
        is complete."""
        if self.pending_question != "green_light":
            raise SoaprlError("no judged episode to commit; end_episode first")
        ep = self._pending
        assert ep is not None
        approved = bool(green_light)
        if approved and self.green_pairs:
            phi = [episode_phi(self.reward_spec, e.states, self.horizon, e.actions) for e in self.episodes]
            approved_phi = episode_phi(self.reward_spec, ep.states, self.horizon, ep.actions)
            self.w = green_light_update(self.w, phi, approved_phi, self.config.soap_alpha, self.update)
        green = approved or ep.index + 1 >= self.config.max_episodes
        ep = replace(ep, green_light=green)
        if self.writer.records_answers:
            self.writer.answer(ep.index, "green_light", int(green), self.w)
        else:
            self.writer.append(ep, self.w, self.policy.theta, self.coach.psi)
            self._saved_theta = self.policy.theta.copy()
        if approved:  # the teacher's own green light, not the episode budget
            self.writer.record_meta("approved_episode", ep.index)
        self.episodes.append(ep)
        self.previous = ep
        self.green = green
        self._pending, self._answered = None, ()
        return ep

    def abandon(self) -> None:
        """Drop the episode in progress (its COACH updates stay in the live policy until
        `finish`, which returns the policy as saved). A committed episode awaiting its answers
        stays in the file; resuming asks them."""
        self.run = None

    def finish(self, teacher: Teacher | None = None, stopped: TeachingStopped | None = None
               ) -> TeachResult:
        """Close the session file and read it back; ``teacher.satisfied`` (a simulated
        teacher's) judges whether the task is solved, else the green light does."""
        self.writer.close()
        task, config = self.task, self.config
        session = read_session(self.path)
        policy = self.policy
        if stopped is not None or self.run is not None:
            # COACH already moved the policy during a dropped episode: return what was saved.
            policy = self._make_policy(self._saved_theta)
        init = self.init_reward
        w, w_abs = split_weights(self.w, self.horizon)
        reward = LinearReward(
            spec=self.reward_spec,
            w=w,
            w_abs=w_abs,
            horizon=self.horizon,
            task=task.name,
            task_hash=task.source_hash,
            method="soap",
            sessions=[*(init.sessions if init else []), session.content_hash],
            config={"soap_alpha": config.soap_alpha, "teach": config.to_dict(), "update": self.update,
                    "green_light": self.green_pairs},
        )
        if session.episodes:
            reward.config["early_end"] = early_end_check(reward, [session])
            if task.search_defaults.get("power", {}).get("consensus"):
                # The task's RL trusts only what an ensemble agrees on: the reward carries one.
                from soaprl.objectives.ensemble import DEFAULT_MEMBERS, add_ensemble
                from soaprl.objectives.soap import SoapLearner

                reward = add_ensemble(SoapLearner(), reward, [session], self.reward_spec,
                                      DEFAULT_MEMBERS, seed=config.seed)
        last = session.episodes[-1] if session.episodes else None
        satisfied = getattr(teacher, "satisfied", None)
        if last is None:
            solved = False
        elif satisfied is not None:
            solved = bool(satisfied(last))
        else:  # a person: the green light is the verdict
            solved = last.green_light
        stall = self.coach.stall_warning()
        return TeachResult(session=session, reward=reward, policy=policy, solved=solved,
                           stopped=stopped, warnings=(stall,) if stall else ())

    def close(self) -> None:
        """Close the session file (every committed episode is on disk)."""
        self.writer.close()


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
    extra_meta: dict[str, Any] | None = None,
) -> TeachResult:
    """Run Algorithm 3 until the green light, recording into ``session_path``.

    ``teacher`` overrides the simulated preset named in the config (a person at a keyboard).
    ``init_reward`` gives w_1 (the paper's second run); ``init_policy`` starts the policy and
    the human model from an earlier session's; ``resume`` continues ``session_path`` itself,
    with the session's own config except ``max_episodes`` when given (the new budget is
    recorded in the session's meta, under ``resumes``); ``extra_meta`` adds entries to a new
    session's metadata. The loop is a
    `TeachingSession` driven by the teacher.
    """
    # A teacher that watches the env it teaches (the keyboard window drawing the live frame)
    # brings that env; everyone else gets one made by the session.
    env = getattr(teacher, "env", None) if teacher is not None else None
    session = TeachingSession(config, session_path, simulated=teacher is None, env=env,
                              init_reward=init_reward, init_policy=init_policy, resume=resume,
                              max_episodes=max_episodes, extra_meta=extra_meta)
    if teacher is None:
        teacher = session.simulated_teacher()
    stopped: TeachingStopped | None = None
    try:
        while not session.finished:
            _tell_reward(teacher, session.reward_w)
            try:
                if session.pending_question is None:  # else: resumed at a question, asked first
                    obs = session.begin_episode()
                    assert session.run is not None
                    run = session.run
                    teacher.start_episode(run.index, obs)
                    while not session.step(teacher.correction(run.state, run.action)):
                        pass
                    session.record_steps()  # committed now: a question left open loses nothing
                ep = session.episode()
                if session.pending_question == "preference":
                    previous = session.previous
                    ep = session.end_episode(0 if previous is None else int(teacher.preference(ep, previous)))
                approved = bool(teacher.green_light([*session.episodes, ep]))
            except TeachingStopped as exc:
                # Esc: the episode in progress is dropped, every finished one is on disk (one
                # awaiting its answers too: --resume asks them).
                stopped = exc
                break
            if approved and session.task.green_light_alone:  # the policy must also do it alone
                approved = check_alone(session.task, session.policy,
                                       session.config.env_options).all_solved
            ep = session.commit(approved)
            if on_episode is not None:
                on_episode(ep, session.reward_w)  # the weights over phi (w_abs aside)
    except BaseException:
        session.writer.close(discard_empty=True)  # a new session that recorded nothing is not left
        raise
    session.close()
    result = session.finish(teacher, stopped)
    if not result.session.episodes:
        return result
    return replace(result, alone=check_alone(session.task, result.policy, session.config.env_options))


def soap_settings(config: TeachConfig, task: Task) -> tuple[int | None, str, bool]:
    """(absorbing horizon or None, SOAP update, green-light pairs) of a run: its config, else the task's."""
    absorbing = task.absorbing if config.absorbing is None else config.absorbing
    horizon = None
    if absorbing:
        check_absorbing_spec(task.reward_features())
        if task.max_steps is None:
            raise SoaprlError(f"task {task.name} declares no step cap; an absorbing end needs one")
        horizon = int(task.max_steps)
    update = check_update(task.soap_update if config.soap_update is None else config.soap_update)
    green = task.soap_green_light if config.soap_green_light is None else config.soap_green_light
    return horizon, update, bool(green)


def _tell_reward(teacher: Teacher, w: np.ndarray) -> None:
    # A person's window shows r(s) = w . phi(s) live; simulated teachers have no use for it.
    hook = getattr(teacher, "set_reward_weights", None)
    if hook is not None:
        hook(w)


def _episode_extras(task: Task, episode: Episode) -> dict:
    return dict(task.episode_extras(episode)) if task.episode_extras is not None else {}


def check_alone(task: Task, policy: LinearPolicy, env_options: Mapping[str, Any] | None = None
                ) -> AloneCheck:
    """Does the taught policy do the task without its teacher? A green light is given to an
    episode the teacher corrected, and a policy that balances only while corrected is not
    taught: roll ``policy`` out with nobody correcting from the task's start (the teaching env)
    and from each of `Task.alone_seeds` (other reset seeds), each judged by the task's success
    test."""
    options = {**task.default_env_options, **dict(env_options or {})}
    starts: list[tuple[str, dict[str, Any]]] = [("start", options)]
    starts += [(f"seed {s}", {**options, "seed": int(s)}) for s in task.alone_seeds]
    lengths, returns, solved = [], [], []
    for _, opts in starts:
        env = task.make_env(**opts)
        try:
            ep = run_episode(env, policy.copy(), None, None, 0)
        finally:
            env.close()
        lengths.append(int(ep.length))
        returns.append(float(ep.baseline_return))
        solved.append(bool(task.solved(ep)))
    return AloneCheck(tuple(s for s, _ in starts), tuple(lengths), tuple(returns), tuple(solved))
