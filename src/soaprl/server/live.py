"""Live teaching over a socket: the server steps the episode, the page shows it and sends keys.

One `TeachingSession` per participant and task, driven here at the
task's dt times the condition's speed. Every frame carries an id (the step it shows); every
keydown/keyup the page sends carries the id of the frame on screen when the key moved, so
the correction is credited (COACH) from the frame the person saw however late the packet
came, and the lag is recorded per key event in the episode's ``extra["keys"]``.

An episode is committed to its session file when its steps end (``committed``); its
questions (better / worse / can't tell, then continue or finish: the green light) are then
asked and each answer recorded on its own (``answer_saved``). A dropped connection drops
only an episode still running; a participant who comes back is asked the open question of a
committed episode first, then continues.

Pace: the server steps every ``dt / speed`` seconds when it can; when the CPU cannot keep
up it slows down rather than skip steps (every step is shown and can be corrected), records
each episode's intended and achieved frame rate and its late frames (``extra["pace"]``),
and tells the page while it lags (``pace``).

Messages are JSON objects with a ``type`` (see ``docs/studies.md``, "The socket protocol").
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import logging
from collections import deque
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.coach import MAX_LAG_STEPS
from soaprl.errors import SoaprlError
from soaprl.server.store import StudyStore, below_pace, participant_id
from soaprl.server.study import Condition, Study, StudyTask
from soaprl.store.sessions import read_session
from soaprl.task import Task, get_task, outcome_text
from soaprl.teachers.keys import KeyMap, KeyState, key_code
from soaprl.teachers.view import TaskView, generic_view
from soaprl.teaching import TeachConfig, TeachingSession

#: Largest socket message the server reads (bytes); a longer one is refused.
MAX_MESSAGE = 1024
#: Messages a connection may send per second, sustained, and in one burst; more are dropped
#: (answered by one error a second). A person holding keys sends two per key press (down,
#: up), a few per second; the page's own messages add a handful per episode.
MAX_RATE = 100.0
MAX_BURST = 200
#: Key events kept per frame on show and per episode; more are ignored with an error. A person
#: moves at most a few keys within one frame (20 ms at 50 Hz); a paused frame takes no more.
MAX_KEYS_PER_FRAME = 8
MAX_KEYS_PER_EPISODE = 4000
#: An episode below this share of its intended frame rate is flagged ``below_pace``.
PACE_FLAG = 0.9
#: The page is told the server lags when the frame rate of the last quarter second (at full
#: pace; 5 to 50 frames) falls below ``PACE_FLAG`` of the intended one, and that it caught
#: up above ``PACE_RECOVER``.
PACE_RECOVER = 0.95
#: Tasks the page draws itself from the state (a few floats a frame); others get images.
CANVAS_TASKS = {"cartpole"}
ANSWERS = {"better": 1, "worse": -1, "cant_tell": 0}
GREEN = {"continue": False, "finish": True}

log = logging.getLogger("soaprl.server")


class ProtocolError(SoaprlError):
    """A message the server cannot accept (malformed, out of order): reported, not fatal."""


class ParticipantError(SoaprlError):
    """A fatal error whose message is meant for the participant (no path, no secret in it)."""


class Disconnected(Exception):  # noqa: N818 (a control-flow signal, not an error)
    """The socket closed."""


def parse_message(text: str | bytes) -> dict[str, Any]:
    """A client message as a dict with a ``type``, or `ProtocolError`."""
    if len(text) > MAX_MESSAGE:
        raise ProtocolError(f"message too long ({len(text)} bytes, at most {MAX_MESSAGE})")
    try:
        msg = json.loads(text)
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise ProtocolError("message is not JSON") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise ProtocolError("message must be a JSON object with a \"type\"")
    return msg


async def to_the_end(future: asyncio.Future) -> Any:
    """The result of ``future``, awaited to its end however often the awaiting task is
    cancelled meanwhile; a cancellation is raised again once it has ended.

    ``asyncio.shield`` alone is not enough: the shielded work goes on, but the awaiting task
    leaves at the first cancellation (and releases what it holds, such as the participant's
    lock) while a session file is still being written or closed.
    """
    cancelled = False
    while not future.done():
        try:
            await asyncio.wait({future})  # wait() never cancels the future it waits for
        except asyncio.CancelledError:
            cancelled = True
    if cancelled:
        raise asyncio.CancelledError
    return future.result()


class MessageGate:
    """A token bucket over one connection's messages (`MAX_RATE` a second, bursts of
    `MAX_BURST`): `admit` says whether a message is read, dropped, or dropped with the one
    error a second the page gets about it."""

    def __init__(self, rate: float = MAX_RATE, burst: int = MAX_BURST) -> None:
        self.rate, self.burst = float(rate), float(burst)
        self.tokens = self.burst
        self.last: float | None = None
        self.warned = -1.0e9
        self.dropped = 0

    def admit(self, now: float) -> str:
        """``read``, ``drop`` or ``warn`` (drop, and tell the page) for a message at ``now``."""
        if self.last is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return "read"
        self.dropped += 1
        if now - self.warned >= 1.0:
            self.warned = now
            return "warn"
        return "drop"


class PaceMeter:
    """One episode's pace: frames shown against the intended rate, paused time excluded.

    `frame` is called as each frame is sent; it returns True/False when the page should be
    told that lag started/ended (over the last second of frames), else None. `record` is
    what the episode's ``extra["pace"]`` keeps.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self.intended_hz = 1.0 / period
        self.frames = 0
        self.late = 0
        self.first: float | None = None
        self.paused_total = 0.0
        self._paused_at: float | None = None
        # The last quarter second's frames at full pace (5 to 50 of them): long enough that one
        # late frame is no lag, short enough that the notice comes within an episode.
        self.window: deque[float] = deque(maxlen=min(50, max(5, int(round(self.intended_hz / 4)))))
        self.lagging = False

    def pause(self, now: float) -> None:
        """The pause began."""
        self._paused_at = now

    def resume(self, now: float) -> None:
        """The pause ended: its time is not the server's."""
        if self._paused_at is not None:
            self.paused_total += now - self._paused_at
            self._paused_at = None
        self.window.clear()

    def frame(self, now: float, late: bool) -> bool | None:
        """Count a frame sent at ``now`` (``late``: more than half a period after its schedule)."""
        if self.first is None:
            self.first = now
        self.frames += 1
        self.late += int(late)
        self.window.append(now)
        if len(self.window) < self.window.maxlen:
            return None
        span = self.window[-1] - self.window[0]
        rate = (len(self.window) - 1) / span if span > 0 else self.intended_hz
        if not self.lagging and rate < PACE_FLAG * self.intended_hz:
            self.lagging = True
            return True
        if self.lagging and rate >= PACE_RECOVER * self.intended_hz:
            self.lagging = False
            return False
        return None

    def achieved_hz(self, end: float) -> float:
        """Steps per second of the episode up to ``end`` (the steps' end), pauses left out."""
        if self.first is None or self.frames < 2:
            return self.intended_hz
        active = end - self.first - self.paused_total
        return self.frames / active if active > 0 else self.intended_hz

    def window_hz(self) -> float:
        """The frame rate over the last frames (see the window's length above)."""
        span = self.window[-1] - self.window[0] if len(self.window) > 1 else 0.0
        return (len(self.window) - 1) / span if span > 0 else self.intended_hz

    def record(self, end: float) -> dict[str, Any]:
        """``extra["pace"]``: intended and achieved Hz, frames, late frames, ``below_pace``."""
        achieved = self.achieved_hz(end)
        return {"intended_hz": round(self.intended_hz, 3), "achieved_hz": round(achieved, 3),
                "frames": self.frames, "late_frames": self.late,
                "below_pace": bool(achieved < PACE_FLAG * self.intended_hz)}


def task_title(spec: StudyTask, task: Task) -> str:
    """What the participant's page calls a task: the study file's ``title``, else its name in words."""
    if spec.title:
        return spec.title
    return {"cartpole": "Cart-pole", "visual-servo": "Visual servoing"}.get(
        task.name, task.name.replace("-", " ").replace("_", " ").capitalize())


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
        # One thread: work submitted runs in order (a close runs after the commit before it).
        self.io = ThreadPoolExecutor(max_workers=1, thread_name_prefix="soaprl-session")
        #: PostgreSQL: the version of the store's session copy this connection extends.
        self._fence: int | None = None
        #: (index, last frame id) of the episode whose steps ended last (see `_late`).
        self._ended: tuple[int, int] | None = None

    async def error(self, message: str) -> None:
        """A clean, non-fatal error message to the page."""
        await self.send({"type": "error", "message": message, "fatal": False})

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

    async def _io(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run ``fn`` on the session thread. If this connection is cancelled meanwhile (a new
        one takes over), the work still runs to its end before the cancellation goes on, so
        nothing is half done when the session is closed."""
        return await to_the_end(asyncio.get_running_loop().run_in_executor(self.io, fn, *args))

    async def run(self) -> None:
        """Teach every task of the participant's order that is not finished yet."""
        try:
            order = self.participant["task_order"]
            by_ref = {t.ref: t for t in self.study.tasks}
            for position, ref in enumerate(order):
                await self.teach_task(by_ref[ref], position)
            await self.send({"type": "done"})
        finally:
            self.io.shutdown(wait=False)  # its work is done: every _io was awaited to its end

    def _open(self, spec: StudyTask, position: int) -> tuple[TeachingSession | None, TaskRuntime]:
        task = get_task(spec.ref)
        path = session_path(self.root, self.hashed, task)
        if self.store.postgres:
            # The store's copy is the session: another process may have taught it further (and
            # a local file a stale commit refused there is replaced by it).
            copy = self.store.session_copy(self.hashed, spec.ref)
            self._fence = None
            if copy is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".db.part")
                tmp.write_bytes(copy[1])
                tmp.replace(path)
                self._fence = copy[2]
        env = task.make_env(**task.default_env_options, render_mode="rgb_array")
        runtime = TaskRuntime.build(spec.ref, env, self.keymap)
        if path.exists():
            done = read_session(path, with_steps=False)
            if done.pending is None and done.episodes and (
                    done.episodes[-1].green_light or len(done.episodes) >= spec.episodes):
                return None, runtime
            return TeachingSession(TeachConfig(), path, simulated=False, env=env, resume=True), runtime
        path.parent.mkdir(parents=True, exist_ok=True)
        config = TeachConfig(task=spec.ref, teacher="browser", max_episodes=spec.episodes,
                             policy=spec.policy, neural=dict(spec.neural))
        meta = study_meta(self.study, self.condition, self.hashed, position)
        return TeachingSession(config, path, simulated=False, env=env, extra_meta=meta), runtime

    async def _open_session(self, spec: StudyTask, position: int
                            ) -> tuple[TeachingSession | None, TaskRuntime]:
        future = asyncio.get_running_loop().run_in_executor(self.io, self._open, spec, position)
        try:
            return await to_the_end(future)
        except asyncio.CancelledError:
            # Cancelled while the file was being opened (a new connection takes over): the
            # open went on to its end; close what it opened, so the session's lock is free.
            if future.exception() is None:
                session = future.result()[0]
                if session is not None:
                    await self._io(session.close)
            raise

    async def teach_task(self, spec: StudyTask, position: int) -> None:
        """Teach one task until the green light or its budget (resuming what is committed)."""
        session, rt = await self._open_session(spec, position)
        if session is None:
            return
        try:
            await self.send({
                "type": "task", "task": rt.task.name, "title": task_title(spec, rt.task),
                "position": position, "tasks": len(self.participant["task_order"]),
                "budget": spec.episodes, "episodes_done": session.writer.next_index,
                "dt": rt.task.dt, "speed": self.condition.speed,
                "render": "canvas" if rt.canvas else "image", "keys": rt.key_names(),
                "directions": {k: list(v) for k, v in rt.view.directions.items()},
                "hints": dict(rt.view.hints), "show_reward": self.condition.show_reward,
                "params": _canvas_params(rt),
            })
            while not session.finished:
                if session.pending_question is None:
                    await self.episode(session, rt, spec)
                await self.questions(session, rt, spec)
        finally:
            # A cancelled connection (a reconnect taking over, even one arriving while this
            # closes after a disconnect) still closes its file before the new one opens it.
            await self._io(session.close)

    async def _wait_for(self, kind: str, allowed: dict[str, Any], why: str) -> Any:
        """The value of the next ``kind`` message (one of ``allowed``); others are answered
        with an error naming what is awaited (``why``)."""
        while True:
            msg = await self.next_message()
            assert msg is not None
            if msg["type"] == kind:
                value = msg.get("value")
                if not isinstance(value, str) or value not in allowed:
                    await self.error(f"{kind}: value must be one of {', '.join(sorted(allowed))}")
                    continue
                return allowed[value]
            if msg["type"] == "_invalid":
                continue
            if msg["type"] == "key":
                if not self._late(msg):
                    await self.error(f"key: no episode is running ({why})")
            else:
                await self.error(f"unexpected message {msg['type']!r} now ({why})")

    async def episode(self, session: TeachingSession, rt: TaskRuntime, spec: StudyTask) -> None:
        """One episode: ready, live steps, committed when the steps end."""
        index = session.writer.next_index
        await self.send({"type": "ready", "episode": index, "number": index + 1})
        await self._start()
        session.begin_episode()
        run = session.run
        assert run is not None
        keys = KeyState(rt.view.directions, run.policy.action_dim)
        w = session.reward_w
        features = rt.task.reward_features()
        period = rt.task.dt / self.condition.speed
        loop = asyncio.get_running_loop()
        sent: dict[int, float] = {}
        keylog: list[list[Any]] = []
        per_frame = [0]
        pace = PaceMeter(period)
        corrections = 0
        deadline = loop.time()
        while True:
            fid = run.t
            # The action is what the person sees the robot do (a simulated participant needs it).
            frame: dict[str, Any] = {"type": "frame", "id": fid, "episode": index,
                                     "action": [round(float(v), 4) for v in run.action],
                                     "state": [round(float(v), 5) for v in run.state],
                                     "corrections": corrections}
            if not rt.canvas:
                frame["image"] = rt.picture(run.state)
            if self.condition.show_reward and np.any(w):
                phi = features(rt.view.observe(run.state))
                frame["reward"] = round(float(w @ phi), 4)
            now = loop.time()
            late = now - deadline > period / 2
            self.stats["frames"] += 1
            self.stats["late"] += int(late)
            sent[fid] = now
            sent.pop(fid - MAX_LAG_STEPS - 1, None)
            per_frame[0] = 0
            await self.send(frame)
            change = pace.frame(now, late)
            if change is not None:
                await self.send({"type": "pace", "lagging": change,
                                 "achieved_hz": round(pace.window_hz(), 2),
                                 "intended_hz": round(pace.intended_hz, 2)})
            if now - deadline > period:
                deadline = now  # fell behind: slow down, do not rush to catch up (see docs)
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
                    await self._key(msg, keys, fid, index, sent, keylog, per_frame, loop.time())
                elif msg["type"] == "pause":
                    await self._toggle_pause(keys)
                elif msg["type"] != "_invalid":
                    await self.error(f"unexpected message {msg['type']!r} during an episode")
                if not was_paused and self.paused:
                    pace.pause(loop.time())
                if was_paused and not self.paused:
                    pace.resume(loop.time())
                    deadline = loop.time() + period  # the frame on show gets its full time
            h = keys.h()
            corrections += int(np.count_nonzero(h))
            if session.step(h, keys.lag):
                break
            keys.new_frame()
        if pace.lagging:
            await self.send({"type": "pace", "lagging": False, "achieved_hz": round(pace.window_hz(), 2),
                             "intended_hz": round(pace.intended_hz, 2)})
        self.paused = False
        self._ended = (index, run.t - 1)
        extra = {"keys": keylog, "pace": pace.record(loop.time())}
        ep = await self._io(self._record, session, rt, spec, lambda: session.record_steps(extra))
        await self.send({"type": "committed", "episode": ep.index, "number": ep.index + 1,
                         "steps": ep.length, "corrections": ep.n_corrections,
                         "outcome_text": outcome_text(rt.task, ep)})

    def _late(self, msg: dict[str, Any]) -> bool:
        """A key event of the episode that just ended, given on one of its last frames, that
        arrived after its end: late (the network, a slow reaction), not wrong; ignored."""
        if self._ended is None:
            return False
        index, last = self._ended
        frame = msg.get("frame")
        return (msg.get("episode") == index and isinstance(frame, int) and not isinstance(frame, bool)
                and 0 <= last - frame <= MAX_LAG_STEPS)

    async def _start(self) -> None:
        while True:
            msg = await self.next_message()
            assert msg is not None
            if msg["type"] == "start":
                return
            if msg["type"] == "key":
                if not self._late(msg):
                    await self.error("key: no episode is running (press start first)")
            elif msg["type"] != "_invalid":
                await self.error(f"unexpected message {msg['type']!r} now (waiting for start)")

    async def questions(self, session: TeachingSession, rt: TaskRuntime, spec: StudyTask) -> None:
        """The committed episode's open questions: the preference (from the second episode
        on), then the green light (not after the budget's last episode); each answer recorded."""
        ep = session.episode()
        number = ep.index + 1
        text = outcome_text(rt.task, ep)
        previous = session.previous
        if session.pending_question == "preference":
            pref = 0
            if previous is not None:
                await self.send({"type": "prompt", "kind": "preference", "episode": ep.index,
                                 "number": number, "outcome": rt.view.outcome(ep),
                                 "outcome_text": text, "previous": rt.view.outcome(previous),
                                 "previous_text": outcome_text(rt.task, previous),
                                 "corrections": ep.n_corrections})
                pref = await self._wait_for("preference", ANSWERS, "answer the question first")
            await self._io(self._record, session, rt, spec, lambda: session.end_episode(pref))
            if previous is not None:
                await self.send({"type": "answer_saved", "episode": ep.index, "kind": "preference"})
        last = ep.index + 1 >= spec.episodes
        green = True
        if not last:
            await self.send({"type": "prompt", "kind": "green_light", "episode": ep.index,
                             "number": number, "outcome": rt.view.outcome(ep), "outcome_text": text,
                             "corrections": ep.n_corrections})
            green = await self._wait_for("green_light", GREEN, "answer the question first")
        await self._io(self._record, session, rt, spec, lambda: session.commit(green))
        if not last:
            await self.send({"type": "answer_saved", "episode": ep.index, "kind": "green_light"})
        if self.on_commit is not None:
            self.on_commit()

    def _record(self, session: TeachingSession, rt: TaskRuntime, spec: StudyTask,
                write: Callable[[], Any]) -> Any:
        """One commit to the session file (``write``), then the store's progress (and, with
        PostgreSQL, the session's copy, fenced: a stale writer is refused)."""
        result = write()
        done = session.episodes
        reward = None
        if done:
            reward = float(session.reward_w @ rt.task.reward_features().summed(done[-1].states))
        pending = [] if session.pending_question is None else [session.episode()]
        recorded = [*done, *pending]
        self._fence = self.store.record_progress(
            self.hashed, spec.ref, len(recorded), sum(e.n_corrections for e in recorded),
            session.finished and session.green, reward, session.path, fence=self._fence,
            below_pace=[e.index for e in recorded if below_pace(e.extra)])
        return result

    async def _toggle_pause(self, keys: KeyState) -> None:
        self.paused = not self.paused
        if not self.paused:
            keys.new_frame()  # taps while paused correct nothing
        await self.send({"type": "paused", "paused": self.paused})

    async def _key(self, msg: dict[str, Any], keys: KeyState, fid: int, index: int,
                   sent: dict[int, float], keylog: list[list[Any]], per_frame: list[int],
                   now: float) -> None:
        kind, name, frame = msg.get("kind"), msg.get("key"), msg.get("frame")
        if kind not in ("down", "up") or not isinstance(name, str) or len(name) > 32:
            await self.error("key: needs kind down/up and a key name")
            return
        episode = msg.get("episode")
        if not isinstance(episode, int) or isinstance(episode, bool):
            await self.error("key: needs the episode it was given in (\"episode\")")
            return
        if episode != index:
            await self.error(f"key: episode {episode} is not the one running ({index})")
            return
        if not isinstance(frame, int) or isinstance(frame, bool):
            await self.error("key: needs the id of the frame on screen (\"frame\")")
            return
        if frame < 0 or frame > fid:
            await self.error(f"key: frame {frame} is out of order: not yet shown (showing frame {fid})")
            return
        if frame < fid - MAX_LAG_STEPS:
            await self.error(f"key: frame {frame} is out of order: more than {MAX_LAG_STEPS} frames "
                             f"old (showing frame {fid})")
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
        per_frame[0] += 1
        if per_frame[0] > MAX_KEYS_PER_FRAME or len(keylog) >= MAX_KEYS_PER_EPISODE:
            if per_frame[0] == MAX_KEYS_PER_FRAME + 1 or len(keylog) == MAX_KEYS_PER_EPISODE:
                await self.error(f"key: too many key events (at most {MAX_KEYS_PER_FRAME} a frame, "
                                 f"{MAX_KEYS_PER_EPISODE} an episode); the rest are ignored")
            return
        lag = fid - frame
        if kind == "down":
            keys.down(action, lag)
        else:
            keys.up(action, lag)
        # Per key event: the step it acted at, the frame it was given on, ms since that frame
        # was sent (the page's reaction plus the network's round trip).
        ms = round((now - sent[frame]) * 1000.0, 2) if frame in sent else None
        keylog.append([fid, frame, kind, action, ms])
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
