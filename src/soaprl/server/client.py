"""Simulated participants: a websocket client that teaches like a simulated teacher.

`SimulatedParticipant` joins a study by its link, consents, and teaches every task
over the socket as a person would: it sees each frame's state, asks a simulated teacher
(any preset, e.g. ``human-like`` with its reaction delay) for the correction, and presses or
releases direction keys when that correction changes, echoing the frame id it reacted to.
``latency`` adds a network delay to everything it sends. A ``timeline`` instead replays
fixed key events (episode, frame, kind, key): the same timeline given to the teaching code
directly must give the same session. It answers the preference and green-light prompts
with the teacher's own answers and fills the questionnaire.
"""

from __future__ import annotations

import asyncio
import json
import time
import urllib.request
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from soaprl.task import get_task
from soaprl.teachers.base import preset
from soaprl.trajectory import Episode

DIRECTION_KEYS = {"left": "left", "right": "right", "up": "up", "down": "down"}


@dataclass
class ClientStats:
    """What a simulated participant measured."""

    frames: int = 0
    """Frames received."""
    late: int = 0
    """Frames that came more than 1.5 periods after the previous one (a stall)."""
    round_trips_ms: list[float] = field(default_factory=list)
    """Per key event: from sending it to the server's acknowledgement (applied to a step)."""
    episodes: int = 0
    """Episodes committed."""
    errors: list[str] = field(default_factory=list)
    """Error messages the server sent."""
    pace: list[dict[str, Any]] = field(default_factory=list)
    """The server's ``pace`` notices (lag started / ended)."""
    taken_over: bool = False
    """Another connection of this participant took over (the server closed this one, 4001)."""
    prompts: list[tuple[str, int]] = field(default_factory=list)
    """(kind, episode) of every question asked, in order."""


def _http(url: str, body: dict | None = None) -> dict[str, Any]:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as resp:  # noqa: S310 (our own server)
        return json.loads(resp.read())


class SimulatedParticipant:
    """One simulated participant (see the module docstring)."""

    def __init__(self, base_url: str, token: str, *, teacher: str = "human-like", seed: int = 0,
                 latency: float = 0.0, timeline: list[tuple[int, int, str, str]] | None = None,
                 max_episodes: int | None = None, answers: dict[str, Any] | None = None,
                 task_files: dict[str, str] | None = None) -> None:
        self.base = base_url.rstrip("/")
        self.token = token
        self.teacher_name = teacher
        self.seed = seed
        self.latency = latency
        self.scripted = timeline is not None
        self.timeline = sorted(timeline or [], key=lambda e: (e[0], e[1]))
        self.max_episodes = max_episodes
        self.answers = answers
        # The server names a task; a task file's path (for the simulated teacher) is ours.
        self.task_files = dict(task_files or {})
        self.stats = ClientStats()
        self._in_flight: set[asyncio.Task] = set()

    def consent(self) -> None:
        """Agree to the consent text."""
        _http(f"{self.base}/api/p/{self.token}/consent", {"agree": True})

    def questionnaire(self) -> dict[str, Any]:
        """Fill the questionnaire (middle of every scale, or ``answers``)."""
        info = _http(f"{self.base}/api/p/{self.token}")
        if info["phase"] != "questionnaire":
            return info
        body = dict(self.answers or {})
        for q in info["questions"]:
            body.setdefault(q["id"], 11 if q["kind"] == "scale" else "simulated")
        return _http(f"{self.base}/api/p/{self.token}/questionnaire", body)

    async def teach(self, stop_after_frames: int | None = None, leave_at: str | None = None) -> None:
        """Connect and teach until the server says done (or ``stop_after_frames`` frames, or
        the first question of kind ``leave_at`` (``preference``, ``green_light``), then drop the
        connection, as a closed laptop or tab would)."""
        import websockets

        ws_url = self.base.replace("http://", "ws://") + f"/ws/{self.token}"
        # No keepalive pings of our own: on loopback they add nothing, and a server starved of
        # CPU (the pace test) would be cut off for a late pong instead of being measured.
        async with websockets.connect(ws_url, max_size=2**22, ping_interval=None) as ws:
            await self._session(ws, stop_after_frames, leave_at)

    async def _send(self, ws: Any, msg: dict[str, Any]) -> None:
        if self.latency <= 0:
            await ws.send(json.dumps(msg))
            return

        async def later(text: str) -> None:
            # On the wire for ``latency`` seconds; the participant meanwhile watches on.
            await asyncio.sleep(self.latency)
            try:
                await ws.send(text)
            except Exception:  # noqa: BLE001 (the connection closed meanwhile)
                pass

        self._in_flight.add(task := asyncio.create_task(later(json.dumps(msg))))
        task.add_done_callback(self._in_flight.discard)

    async def _session(self, ws: Any, stop_after: int | None, leave_at: str | None = None) -> None:
        task = teacher = None
        period = 0.02
        first_time = None
        pressed: dict[int, str | None] = {}
        pending: list[tuple[float, int]] = []  # (sent time, frame id) of key events in flight
        episodes_done = 0
        prev_ep: Episode | None = None
        last_ep: Episode | None = None  # committed when its steps ended; the previous one from the next
        ep_states: list[np.ndarray] = []
        ep_index = 0
        frames_seen = 0
        while True:
            msg = json.loads(await ws.recv())
            kind = msg["type"]
            if kind == "error":
                self.stats.errors.append(msg["message"])
                if msg.get("fatal"):
                    return
            elif kind == "taken_over":
                self.stats.taken_over = True
                return
            elif kind == "pace":
                self.stats.pace.append(msg)
            elif kind == "task":
                task = get_task(self._ref(msg["task"]))
                period = msg["dt"] / msg["speed"]
                episodes_done = msg["episodes_done"]
                noise = preset(self.teacher_name, dt=task.dt, max_episodes=msg["budget"])
                env = task.make_env(**task.default_env_options)
                rng = np.random.default_rng([self.seed, episodes_done])
                teacher = task.make_teacher(noise, rng, env)
                dims = {tuple(v): k for k, v in msg["directions"].items()}
                self._dims = dims
                prev_ep = last_ep = None
            elif kind == "key_ack":
                if pending:
                    sent, _ = pending.pop(0)
                    self.stats.round_trips_ms.append((time.perf_counter() - sent) * 1000.0)
            elif kind == "ready":
                if last_ep is not None:
                    prev_ep = last_ep
                ep_index = msg["episode"]
                first_time = None
                pressed = {}
                ep_states = []
                await self._send(ws, {"type": "start"})
            elif kind == "frame":
                now = time.perf_counter()
                frames_seen += 1
                self.stats.frames += 1
                if first_time is not None and now - first_time > 1.5 * period:
                    self.stats.late += 1
                first_time = now
                if stop_after is not None and frames_seen >= stop_after:
                    return
                state = np.asarray(msg["state"], dtype=np.float64)
                ep_states.append(state)
                if msg["id"] == 0 and teacher is not None:
                    teacher.start_episode(ep_index, state)
                await self._react(ws, msg, teacher, pressed, pending, now)
            elif kind == "prompt" and msg["kind"] == leave_at:
                self.stats.prompts.append((msg["kind"], msg["episode"]))
                return
            elif kind == "prompt" and msg["kind"] == "preference":
                assert teacher is not None
                self.stats.prompts.append(("preference", msg["episode"]))
                ep_index = msg["episode"]
                ep = self._episode(ep_index, ep_states)
                value = {1: "better", -1: "worse", 0: "cant_tell"}[int(teacher.preference(ep, prev_ep))
                                                                    if prev_ep is not None else 0]
                await self._send(ws, {"type": "preference", "value": value})
            elif kind == "prompt" and msg["kind"] == "green_light":
                assert teacher is not None
                self.stats.prompts.append(("green_light", msg["episode"]))
                ep_index = msg["episode"]
                ep = self._episode(ep_index, ep_states)
                enough = self.max_episodes is not None and ep_index + 1 >= self.max_episodes
                green = enough or bool(teacher.green_light([ep]))
                await self._send(ws, {"type": "green_light", "value": "finish" if green else "continue"})
            elif kind == "committed":
                self.stats.episodes += 1
                last_ep = self._episode(ep_index, ep_states)
            elif kind == "done":
                return

    def _ref(self, name: str) -> str:
        return self.task_files.get(name, name)

    def _episode(self, index: int, states: list[np.ndarray]) -> Episode:
        arr = np.array(states) if states else np.zeros((0, 4))
        n = len(states)
        return Episode(index=index, states=arr, actions=np.zeros((n, 1)),
                       corrections=np.zeros((n, 1), dtype=np.int8), baseline_return=float(n),
                       terminated=True)

    async def _react(self, ws: Any, msg: dict[str, Any], teacher: Any, pressed: dict,
                     pending: list, now: float) -> None:
        fid, ep = msg["id"], msg["episode"]
        if self.scripted:
            due = [e for e in self.timeline if e[0] == ep and e[1] == fid]
            for e in due:
                self.timeline.remove(e)
                pending.append((time.perf_counter(), fid))
                await self._send(ws, {"type": "key", "kind": e[2], "key": e[3], "frame": fid,
                                      "episode": ep})
            return
        if teacher is None:
            return
        state = np.asarray(msg["state"], dtype=np.float64)
        h = np.asarray(teacher.correction(state, np.asarray(msg["action"], dtype=np.float64)))
        for dim in range(h.shape[0]):
            want = self._dims.get((dim, int(h[dim]))) if h[dim] else None
            have = pressed.get(dim)
            if want == have:
                continue
            if have is not None:
                pending.append((time.perf_counter(), fid))
                await self._send(ws, {"type": "key", "kind": "up", "key": DIRECTION_KEYS[have],
                                      "frame": fid, "episode": ep})
            if want is not None:
                pending.append((time.perf_counter(), fid))
                await self._send(ws, {"type": "key", "kind": "down", "key": DIRECTION_KEYS[want],
                                      "frame": fid, "episode": ep})
            pressed[dim] = want
