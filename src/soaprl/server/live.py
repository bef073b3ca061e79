"""Live teaching over a socket: the server steps the episode, the page shows it and sends keys.

One `TeachingSession` per participant and task, driven here at the
task's dt times the condition's speed. Every frame carries an id (the step it shows); every
keydown/keyup the page sends carries the id of the frame on screen when the key moved, so
the correction is credited (COACH) from the frame the person saw however late the packet
came, and the lag is recorded per key event in the episode's ``extra["keys"]``. After each
episode: better / worse / can't tell, then continue or finish (the green light). A dropped
connection drops the episode in progress; a reconnect continues after the last committed
episode (the session file is resumed).

Messages are JSON objects with a ``type`` (see ``docs/studies.md``, "The socket protocol").
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.coach import MAX_LAG_STEPS
from soaprl.errors import SoaprlError
from soaprl.server.store import StudyStore, participant_id
from soaprl.server.study import Condition, Study, StudyTask
from soaprl.store.sessions import read_session
from soaprl.task import Task, get_task
from soaprl.teachers.keys import KeyMap, KeyState, key_code
from soaprl.teachers.view import TaskView, generic_view
from soaprl.teaching import TeachConfig, TeachingSession

#: Largest socket message the server reads (bytes); a longer one is refused.
MAX_MESSAGE = 1024
#: Tasks the page draws itself from the state (a few floats a frame); others get images.
CANVAS_TASKS = {"cartpole"}
ANSWERS = {"better": 1, "worse": -1, "cant_tell": 0}


class ProtocolError(SoaprlError):
    """A message the server cannot accept (malformed, out of order): reported, not fatal."""


class Disconnected(Exception):  # noqa: N818 (a control-flow signal, not an error)
    """The socket closed."""


def parse_message(text: str | bytes) -> dict[str, Any]:
    """A client message as a dict with a ``type``, or `ProtocolError`."""
    if len(text) > MAX_MESSAGE:
        raise ProtocolError(f"message too long ({len(text)} bytes, at most {MAX_MESSAGE})")
    try:
        msg = json.loads(text)
    except (ValueError, UnicodeDecodeError):
        raise ProtocolError("message is not JSON") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise ProtocolError("message must be a JSON object with a \"type\"")
    return msg


@dataclass
class TaskRuntime:
    """What the server needs to show one task: its view, keys and drawing."""

    task: Task
    view: TaskView
    keymap: KeyMap
    env: Any

    @classmethod
    def build(cls, ref: str, env: Any, keymap: KeyMap | None = None) -> TaskRuntime:
        """The runtime of task ``ref`` teaching on ``env`` (made with ``render_mode``)."""
        task = get_task(ref)
        if task.keyboard_view is not None:
            view = task.keyboard_view(env)
        else:
            view = generic_view(task.name, env, task.keys or None)
        return cls(task=task, view=view, keymap=keymap or KeyMap.default(), env=env)

    @property
    def canvas(self) -> bool:
        """The page draws this task from its state."""
        return self.task.name in CANVAS_TASKS

    def picture(self, state: np.ndarray) -> str:
        """The frame as a JPEG data URL (tasks the page cannot draw)."""
        from PIL import Image

        image = np.asarray(self.view.draw(state))[:, :, :3].astype(np.uint8)
        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format="JPEG", quality=70)
        return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode()

    def key_names(self) -> dict[str, str]:
        """pygame key name -> action, for the page (it sends names, the server maps them)."""
        import pygame

        out = {}
        for action, codes in self.keymap.bindings.items():
            for code in codes:
                out[pygame.key.name(code)] = action
        return out


def session_path(root: Path, hashed: str, task: Task) -> Path:
    """Where a participant's session of ``task`` is taught: ``<root>/<participant id>-<task>.db``."""
    return root / f"{participant_id(hashed)}-{task.name}.db"


def study_meta(study: Study, condition: Condition, hashed: str, position: int) -> dict[str, Any]:
    """The study's entries in a session's metadata."""
    return {"study": {"name": study.name, "file_hash": study.source_hash, "condition": condition.name,
                      "participant": participant_id(hashed), "task_position": position,
                      "speed": condition.speed, "show_reward": condition.show_reward}}


Send = Callable[[dict[str, Any]], Awaitable[None]]


class LiveTeaching:
    """One connection of one participant: teaches their tasks in their order.

    ``send`` writes a message; ``inbox`` yields parsed client messages (``None`` when the
    socket closed). ``clock`` is the event loop's.
    """

    def __init__(self, study: Study, store: StudyStore, participant: dict[str, Any], root: Path,
                 send: Send, inbox: asyncio.Queue, on_commit: Callable[[], None] | None = None,
                 stats: dict[str, int] | None = None) -> None:
        self.study = study
        self.store = store
        self.participant = participant
        self.hashed = participant["token_hash"]
        self.condition = study.condition(participant["condition"])
        self.root = root
        self.send = send
        self.inbox = inbox
        self.on_commit = on_commit
        self.paused = False
        self.keymap = study.keymap()
        # Frames sent, and those sent more than half a period after their schedule (shared
        # by every connection of a server: the dashboard's and the load benchmark's figure).
        self.stats = stats if stats is not None else {}
        self.stats.setdefault("frames", 0)
        self.stats.setdefault("late", 0)
        # The session file is opened, committed and closed on one thread of its own, so a
        # slow disk (fsync) or PostgreSQL upload never stalls the other participants' frames.
        self.io = ThreadPoolExecutor(max_workers=1, thread_name_prefix="soaprl-session")

    async def error(self, message: str) -> None:
        """A clean error message to the page."""
        await self.send({"type": "error", "message": message})

    async def next_message(self, timeout: float | None = None) -> dict[str, Any] | None:
        """The next valid client message (errors are answered and skipped); None on timeout."""
        try:
            item = await (asyncio.wait_for(self.inbox.get(), timeout) if timeout is not None
                          else self.inbox.get())
        except TimeoutError:
            return None
        if item is None:
            raise Disconnected
        if isinstance(item, ProtocolError):
            await self.error(str(item))
            return {"type": "_invalid"}
        return item

    async def _io(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.io, lambda: fn(*args, **kwargs))

    async def run(self) -> None:
        """Teach every task of the participant's order that is not finished yet."""
        try:
            order = self.participant["task_order"]
            by_ref = {t.ref: t for t in self.study.tasks}
            for position, ref in enumerate(order):
                await self.teach_task(by_ref[ref], position)
            await self.send({"type": "done"})
        finally:
            self.io.shutdown(wait=True)

    def _open(self, spec: StudyTask, position: int) -> tuple[TeachingSession | None, TaskRuntime]:
        task = get_task(spec.ref)
        path = session_path(self.root, self.hashed, task)
        if self.store.postgres:
            # Another process may have taught this session further: take the store's copy.
            copy = self.store.session_copy(self.hashed, spec.ref)
            local = len(read_session(path, with_steps=False).episodes) if path.exists() else -1
            if copy is not None and copy[0] > local:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".db.part")
                tmp.write_bytes(copy[1])
                tmp.replace(path)
        env = task.make_env(**task.default_env_options, render_mode="rgb_array")
        runtime = TaskRuntime.build(spec.ref, env, self.keymap)
        if path.exists():
            done = read_session(path, with_steps=False)
            if done.episodes and (done.episodes[-1].green_light or len(done.episodes) >= spec.episodes):
                return None, runtime
            return TeachingSession(TeachConfig(), path, simulated=False, env=env, resume=True), runtime
        path.parent.mkdir(parents=True, exist_ok=True)
        config = TeachConfig(task=spec.ref, teacher="browser", max_episodes=spec.episodes)
        meta = study_meta(self.study, self.condition, self.hashed, position)
        return TeachingSession(config, path, simulated=False, env=env, extra_meta=meta), runtime

    async def teach_task(self, spec: StudyTask, position: int) -> None:
        """Teach one task until the green light or its budget (resuming what is committed)."""
        session, rt = await self._io(self._open, spec, position)
        if session is None:
            return
        try:
            await self.send({
                "type": "task", "task": rt.task.name, "position": position,
                "tasks": len(self.participant["task_order"]), "budget": spec.episodes,
                "episodes_done": len(session.episodes), "dt": rt.task.dt, "speed": self.condition.speed,
                "render": "canvas" if rt.canvas else "image", "keys": rt.key_names(),
                "directions": {k: list(v) for k, v in rt.view.directions.items()},
                "hints": dict(rt.view.hints), "show_reward": self.condition.show_reward,
                "params": _canvas_params(rt),
            })
            while not session.finished:
                await self.episode(session, rt, spec)
        finally:
            # Shielded: a cancelled connection (a reconnect taking over) still closes its file
            # before the new one opens it.
            await asyncio.shield(self._io(session.close))

    async def _wait_for(self, kinds: set[str], allowed: dict[str, set[str]] | None = None
                        ) -> dict[str, Any]:
        while True:
            msg = await self.next_message()
            assert msg is not None
            if msg["type"] in kinds:
                if allowed and str(msg.get("value")) not in allowed.get(msg["type"], set()):
                    await self.error(f"{msg['type']}: value must be one of "
                                     f"{', '.join(sorted(allowed[msg['type']]))}")
                    continue
                return msg
            if msg["type"] == "key":
                continue  # keys between episodes correct nothing
            if msg["type"] != "_invalid":
                await self.error(f"unexpected message {msg['type']!r} now")

    async def episode(self, session: TeachingSession, rt: TaskRuntime, spec: StudyTask) -> None:
        """One episode: ready, live steps, the preference, the green light, the commit."""
        index = session.writer.next_index
        await self.send({"type": "ready", "episode": index})
        await self._wait_for({"start"})
        session.begin_episode()
        run = session.run
        assert run is not None
        keys = KeyState(rt.view.directions, run.policy.action_dim)
        w = session.reward_w
        features = rt.task.reward_features()
        period = rt.task.dt / self.condition.speed
        loop = asyncio.get_running_loop()
        sent: dict[int, float] = {}
        log: list[list[Any]] = []
        deadline = loop.time()
        while True:
            fid = run.t
            # The action is what the person sees the robot do (a simulated participant needs it).
            frame: dict[str, Any] = {"type": "frame", "id": fid, "episode": index,
                                     "action": [round(float(v), 4) for v in run.action],
                                     "state": [round(float(v), 5) for v in run.state]}
            if not rt.canvas:
                frame["image"] = rt.picture(run.state)
            if self.condition.show_reward and np.any(w):
                phi = features(rt.view.observe(run.state))
                frame["reward"] = round(float(w @ phi), 4)
            now = loop.time()
            self.stats["frames"] += 1
            if now - deadline > period / 2:
                self.stats["late"] += 1
            sent[fid] = now
            sent.pop(fid - MAX_LAG_STEPS - 1, None)
            await self.send(frame)
            if now - deadline > period:
                deadline = now  # fell behind: do not rush to catch up
            deadline += period
            while True:
                if self.paused:
                    msg = await self.next_message()
                else:
                    remaining = deadline - loop.time()
                    if remaining <= 0:
                        break
                    msg = await self.next_message(remaining)
                    if msg is None:
                        break
                assert msg is not None
                was_paused = self.paused
                if msg["type"] == "key":
                    await self._key(msg, keys, fid, index, sent, log, loop.time())
                elif msg["type"] == "pause":
                    await self._toggle_pause(keys)
                elif msg["type"] != "_invalid":
                    await self.error(f"unexpected message {msg['type']!r} during an episode")
                if was_paused and not self.paused:
                    deadline = loop.time() + period  # the frame on show gets its full time
            if session.step(keys.h(), keys.lag):
                break
            keys.new_frame()
        ep = session.episode()
        previous = session.previous
        pref = 0
        if previous is not None:
            await self.send({"type": "prompt", "kind": "preference", "episode": index,
                             "outcome": rt.view.outcome(ep), "previous": rt.view.outcome(previous),
                             "corrections": ep.n_corrections})
            answer = await self._wait_for({"preference"}, {"preference": set(ANSWERS)})
            pref = ANSWERS[str(answer["value"])]
        judged = session.end_episode(pref)
        last = judged.index + 1 >= spec.episodes
        green = True
        if not last:
            await self.send({"type": "prompt", "kind": "green_light", "episode": index,
                             "outcome": rt.view.outcome(ep), "corrections": ep.n_corrections})
            answer = await self._wait_for({"green_light"}, {"green_light": {"continue", "finish"}})
            green = answer["value"] == "finish"
        committed = await self._io(self._commit, session, rt, spec, green, log)
        if self.on_commit is not None:
            self.on_commit()
        await self.send({"type": "committed", "episode": index, "green_light": committed.green_light,
                         "steps": committed.length, "corrections": committed.n_corrections})

    def _commit(self, session: TeachingSession, rt: TaskRuntime, spec: StudyTask, green: bool,
                log: list) -> Any:
        committed = session.commit(green, extra={"keys": log})
        reward = float(session.reward_w @ rt.task.reward_features().summed(committed.states))
        corrections = sum(e.n_corrections for e in session.episodes)
        self.store.record_progress(self.hashed, spec.ref, len(session.episodes), corrections,
                                   committed.green_light, reward, session.path)
        return committed

    async def _toggle_pause(self, keys: KeyState) -> None:
        self.paused = not self.paused
        if not self.paused:
            keys.new_frame()  # taps while paused correct nothing
        await self.send({"type": "paused", "paused": self.paused})

    async def _key(self, msg: dict[str, Any], keys: KeyState, fid: int, index: int,
                   sent: dict[int, float], log: list[list[Any]], now: float) -> None:
        kind, name, frame = msg.get("kind"), msg.get("key"), msg.get("frame")
        if kind not in ("down", "up") or not isinstance(name, str) or len(name) > 32:
            await self.error("key: needs kind down/up and a key name")
            return
        if not isinstance(frame, int) or isinstance(frame, bool) or msg.get("episode", index) != index:
            await self.error("key: needs the id of the frame on screen (of this episode)")
            return
        if frame > fid or frame < fid - MAX_LAG_STEPS:
            await self.error(f"key: frame {frame} is out of order (showing frame {fid})")
            return
        try:
            action = key_action(self.keymap, name)
        except SoaprlError as exc:
            await self.error(str(exc))
            return
        if action == "pause" and kind == "down":
            await self._toggle_pause(keys)
            return
        if action not in keys.directions:
            return
        lag = fid - frame
        if kind == "down":
            keys.down(action, lag)
        else:
            keys.up(action, lag)
        # Per key event: the step it acted at, the frame it was given on, ms since that frame
        # was sent (the page's reaction plus the network's round trip).
        ms = round((now - sent[frame]) * 1000.0, 2) if frame in sent else None
        log.append([fid, frame, kind, action, ms])
        # The page (and a simulated participant) learn the correction's round trip from this.
        await self.send({"type": "key_ack", "step": fid, "frame": frame, "lag": lag})


def key_action(keymap: KeyMap, name: str) -> str | None:
    """The action a key name (pygame's) means in ``keymap`` (the window's ``[keys]`` table)."""
    return keymap.action_of(key_code(name))


def _canvas_params(rt: TaskRuntime) -> dict[str, float]:
    """What the page's cart-pole drawing needs (pole half length, track limit)."""
    if not rt.canvas:
        return {}
    params = getattr(rt.env.unwrapped, "params", None)
    out = {}
    for name in ("half_length", "x_threshold", "theta_threshold"):
        value = getattr(params, name, None)
        if isinstance(value, int | float):
            out[name] = float(value)
    return out
