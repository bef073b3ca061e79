"""Taught episodes as a Minari dataset, for the offline-RL and imitation ecosystem.

`export_minari` writes one Minari episode per taught episode of a finished session:

- ``observations`` (T + 1 rows: the T states acted in, then the state the episode ended in),
  ``actions`` (the T executed actions, in the task env's action units), ``rewards`` (the
  env's own reward per step, or a learned reward's r(s_t) with ``reward=``),
  ``terminations`` and ``truncations`` (the last step's: failure, or the step cap);
- per-step ``infos`` with T + 1 rows, row t belonging to observation t as in Minari's own
  collector: ``correction`` (the teacher's h of the action taken there, 0 after the last),
  ``env_reward`` (the env's reward of the step into observation t, 0 at the start), and
  with a learned reward ``learned_reward`` (r of observation t);
- per-episode metadata (``dataset.storage.get_episode_metadata([i])``): ``preference``
  (p_j against the previous episode), ``soap_w`` (the SOAP weights after the episode),
  ``green_light``, ``baseline_return``, ``teaching_index`` and the task's ``extra`` scalars;
- dataset metadata ``soaprl`` (``dataset.storage.metadata["soaprl"]``): the task and its
  hash, the teacher, seed, session hash, ``soap_w_init``, the attached reward's method and
  identity hash, and the soaprl version.

A session stores states, actions and corrections but not the per-step env rewards nor the
state after the last action, so each episode is replayed on the session's own env from its
fixed start with the recorded actions. The replay must reproduce every recorded state (the
task envs are deterministic); an env that does not is refused rather than exported with
made-up rewards. Everything is checked and replayed before the first byte is written; a
failed write removes the half-made dataset.
"""

from __future__ import annotations

import os
import shutil
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.store.sessions import read_session
from soaprl.task import Task
from soaprl.trajectory import Episode, Session

#: How far a replayed state may be from the recorded one (relative, plus this absolute).
REPLAY_TOLERANCE = 1e-9


def require_minari() -> None:
    """A one-line error when Minari (with its HDF5 storage) is not installed."""
    try:
        import h5py  # noqa: F401
        import minari  # noqa: F401
    except ImportError:
        raise SoaprlError("exporting to Minari needs minari and h5py: install soaprl[minari] "
                          "(pip install 'soaprl[minari]')") from None


@dataclass(frozen=True)
class Replayed:
    """What a replay of one taught episode adds to the session's record."""

    observations: np.ndarray
    """(T + 1, obs_size): the recorded states, then the final one."""
    env_rewards: np.ndarray
    """(T,) the env's reward of each step."""
    terminated: bool
    """The last step ended the episode by failure."""
    truncated: bool
    """The last step ended it at the step cap."""


def _env_options(options: Mapping[str, Any]) -> dict[str, Any]:
    # JSON turned tuples into lists; the env constructors take the tuples the session had.
    return {k: tuple(v) if isinstance(v, list) else v for k, v in options.items()}


def replay(task: Task, env_options: Mapping[str, Any], episode: Episode, what: str) -> Replayed:
    """Replay ``episode``'s actions on a fresh env of ``task``; checked against its states."""
    env = task.make_env(**{**task.default_env_options, **_env_options(env_options)})
    obs, _ = env.reset()
    states = np.asarray(episode.states, dtype=np.float64)
    observations = [np.asarray(obs, dtype=np.float64).reshape(-1)]
    rewards = []
    terminated = truncated = False
    for t, action in enumerate(np.asarray(episode.actions)):
        if not np.allclose(observations[t], states[t], rtol=REPLAY_TOLERANCE, atol=REPLAY_TOLERANCE):
            gap = float(np.max(np.abs(observations[t] - states[t])))
            raise SoaprlError(f"{what}: replaying episode {episode.index} does not reproduce its "
                              f"state {t} (off by {gap:.3g}): the env is not deterministic, so the "
                              "step rewards cannot be recovered")
        if terminated or truncated:
            raise SoaprlError(f"{what}: replaying episode {episode.index} ends after {t} of "
                              f"{episode.length} steps")
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(np.asarray(obs, dtype=np.float64).reshape(-1))
        rewards.append(float(reward))
    env.close()
    if not (terminated or truncated):
        raise SoaprlError(f"{what}: replaying episode {episode.index} does not end after its "
                          f"{episode.length} steps")
    return Replayed(np.stack(observations), np.asarray(rewards), bool(terminated), bool(truncated))


def check_finished(session: Session, what: str) -> None:
    """Refuse a session without episodes or still being taught (no green light yet)."""
    if not session.episodes:
        raise SoaprlError(f"{what}: the session has no finished episode to export")
    if not session.episodes[-1].green_light:
        raise SoaprlError(f"{what}: the session is unfinished (no green light after episode "
                          f"{session.episodes[-1].index}); finish it with soaprl teach --resume "
                          "before exporting")


def check_dataset_id(dataset_id: str) -> None:
    """Refuse an id Minari cannot parse (it needs a version: ``[NAMESPACE/]NAME-vN``)."""
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):
        raise SoaprlError(f"bad --dataset-id {dataset_id!r}: Minari ids are [NAMESPACE/]NAME-vN, "
                          "e.g. soaprl/cartpole-taught-v0") from None


@contextmanager
def _datasets_root(root: Path | None) -> Iterator[Path]:
    # Minari finds its datasets through MINARI_DATASETS_PATH (read at every call); set it for
    # the export only, so nothing else in this process is redirected.
    from minari.storage.datasets_root_dir import get_dataset_path

    old = os.environ.get("MINARI_DATASETS_PATH")
    if root is not None:
        # Absolute: Minari joins a relative root onto paths it has already joined it onto.
        os.environ["MINARI_DATASETS_PATH"] = str(root.resolve())
    try:
        yield Path(get_dataset_path())
    finally:
        if root is not None:
            if old is None:
                os.environ.pop("MINARI_DATASETS_PATH", None)
            else:
                os.environ["MINARI_DATASETS_PATH"] = old


def export_minari(
    session: str | Path | Session,
    dataset_id: str,
    *,
    reward: LinearReward | str | Path | None = None,
    out: str | Path | None = None,
    task: str | Path | Task | None = None,
) -> Path:
    """Write the finished ``session`` as the Minari dataset ``dataset_id``; its folder.

    Args:
        session: A session file (or a [`Session`][soaprl.trajectory.Session]), with the green light.
        dataset_id: Minari's ``[NAMESPACE/]NAME-vN``; an existing dataset is never replaced.
        reward: A learned reward of the session's task: its r(s_t) become the dataset's rewards
            (the env's stay in ``infos["env_reward"]``).
        out: The datasets root (Minari's ``MINARI_DATASETS_PATH``); default: Minari's own
            (``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``).
        task: The task, where the session's recorded task file moved.

    Returns:
        The dataset's folder; ``minari.load_dataset(dataset_id)`` reads it back with
        ``MINARI_DATASETS_PATH`` set to ``out``.
    """
    require_minari()
    from soaprl._version import __version__
    from soaprl.taskfile import task_for

    check_dataset_id(dataset_id)
    loaded = session if isinstance(session, Session) else read_session(session)
    what = loaded.path or "the session"
    check_finished(loaded, what)
    spec_task = task if isinstance(task, Task) else task_for(loaded.config, what, task)
    if isinstance(task, Task):
        spec_task.check_identity(loaded.config, what)
    learned = None
    if reward is not None:
        spec = spec_task.reward_features()
        if isinstance(reward, LinearReward):
            try:
                reward.check_task(spec_task.name, spec, task_hash=spec_task.source_hash)
            except SoaprlError as exc:
                raise SoaprlError(f"--reward: {exc}") from None
            learned = reward
        else:
            learned = LinearReward.load(reward, task=spec_task.name, spec=spec,
                                        task_hash=spec_task.source_hash)
    env_options = dict(loaded.config.get("config", {}).get("env_options", {}))
    replays = [replay(spec_task, env_options, ep, what) for ep in loaded.episodes]
    env = spec_task.make_env(**{**spec_task.default_env_options, **_env_options(env_options)})
    buffers = [_buffer(i, ep, rp, learned) for i, (ep, rp) in enumerate(zip(loaded.episodes, replays,
                                                                            strict=True))]
    metadata = {
        "task": spec_task.name, "task_hash": spec_task.source_hash,
        "task_file": loaded.config.get("task_file"), "teacher": loaded.config.get("teacher"),
        "seed": loaded.config.get("seed"), "session": loaded.content_hash,
        "soap_alpha": loaded.soap_alpha, "soap_w_init": np.asarray(loaded.w_init).tolist(),
        "rewards": "env" if learned is None else "learned",
        "reward_method": None if learned is None else learned.method,
        "reward_identity": None if learned is None else learned.identity_hash(),
        "soaprl_version": __version__,
    }
    with _datasets_root(None if out is None else Path(out)) as root:
        import minari

        target = root / dataset_id
        if target.exists():
            raise SoaprlError(f"{target} already exists: a Minari dataset is never overwritten; "
                              "choose another --dataset-id or --out")
        try:
            with warnings.catch_warnings():
                # Minari warns about every field left unset (code link, eval env, e-mail).
                warnings.simplefilter("ignore", UserWarning)
                dataset = minari.create_dataset_from_buffers(
                    dataset_id, buffers, env=None, observation_space=env.observation_space,
                    action_space=env.action_space, algorithm_name=f"COACH+SOAP ({metadata['teacher']})",
                    author="soaprl", description=f"{len(buffers)} episodes of {spec_task.name} taught "
                    f"with corrective feedback (soaprl {__version__})",
                )
            dataset.storage.update_metadata({"soaprl": metadata})
            dataset.storage.update_episode_metadata(
                [_episode_metadata(ep, w) for ep, w in zip(loaded.episodes, loaded.weights, strict=True)])
        except OSError as exc:
            shutil.rmtree(target, ignore_errors=True)  # no half-made dataset left behind
            raise SoaprlError(f"cannot write the dataset {target}: "
                              f"{exc.strerror or ' '.join(str(exc).split())}") from None
        except BaseException:
            shutil.rmtree(target, ignore_errors=True)  # no half-made dataset left behind
            raise
    env.close()
    return target


def _buffer(i: int, ep: Episode, rp: Replayed, learned: LinearReward | None) -> Any:
    from minari.data_collector import EpisodeBuffer

    T = ep.length
    corrections = np.zeros((T + 1, ep.corrections.shape[1]), dtype=np.int8)
    corrections[:T] = ep.corrections
    env_reward = np.concatenate([[0.0], rp.env_rewards])
    infos: dict[str, Any] = {"correction": corrections, "env_reward": env_reward}
    rewards = rp.env_rewards
    if learned is not None:
        values = learned.batch(rp.observations)
        infos["learned_reward"] = values
        rewards = values[:T]  # r(s_t) of the state each action was taken in
    done = np.zeros(T, dtype=bool)
    terminations, truncations = done.copy(), done.copy()
    terminations[-1], truncations[-1] = rp.terminated, rp.truncated and not rp.terminated
    return EpisodeBuffer(id=i, observations=rp.observations, actions=np.asarray(ep.actions),
                         rewards=np.asarray(rewards, dtype=np.float64), terminations=terminations,
                         truncations=truncations, infos=infos)


def _episode_metadata(ep: Episode, w: np.ndarray) -> dict[str, Any]:
    meta: dict[str, Any] = {
        "teaching_index": ep.index, "preference": ep.preference, "green_light": ep.green_light,
        "baseline_return": ep.baseline_return, "soap_w": np.asarray(w, dtype=np.float64),
    }
    # Task scalars (e.g. the arm's tracking error) under their own names, prefixed.
    meta.update({f"extra_{k}": v for k, v in ep.extra.items() if isinstance(v, int | float | bool)})
    return meta
