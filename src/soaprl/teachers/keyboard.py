"""A person at the keyboard as a `Teacher`: a live pygame window.

The teaching loop calls `KeyboardTeacher.correction` once per env step. That call
draws the task from the state alone, shows it for ``dt / speed`` seconds while reading the
keyboard, and returns the correction h the person gave during that time: a direction key
held down (or tapped within the frame) gives -1 or +1 on its action dimension. After each
episode the window asks whether it was better or worse than the previous one and whether
to continue or finish (the green light).

Nothing here steps the env: the window draws from ``info["state"]`` (what the loop passes
to ``correction``) with the task's own drawing code, or, for a task without one, shows the
live ``rgb_array`` frame of the env being taught (`generic_view`;
that env is `KeyboardTeacher.env`, which the teaching loop then steps). The same loop
runs a simulated teacher or a person. Key presses come from pygame's event queue, which is
also how tests and the screenshot script drive it: `ScriptedKeys` posts ``KEYDOWN``/``KEYUP`` events
from the per-frame ``on_frame`` hook.

Ending early: Esc (or closing the window) raises `TeachingStopped`. The session file
already holds every finished episode (one whose questions were left open too: the loop
commits an episode when its steps end); ``soaprl teach ... --resume SESSION.db`` continues
it, asking an open question first.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # keep stdout clean for --json

import numpy as np  # noqa: E402
import pygame  # noqa: E402

from soaprl.errors import SoaprlError  # noqa: E402
from soaprl.features import RBFSpec  # noqa: E402
from soaprl.teachers.base import TeachingStopped  # noqa: E402
from soaprl.teachers.keys import KeyMap, KeyState  # noqa: E402
from soaprl.teachers.view import TaskView, generic_view  # noqa: E402
from soaprl.trajectory import Episode  # noqa: E402

#: Any of these set means SDL has somewhere to open a window (or is told not to need one).
DISPLAY_VARS = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")
NO_DISPLAY = (
    "the keyboard teacher needs a display and none was found (DISPLAY and WAYLAND_DISPLAY "
    "are unset); run it in a desktop session, or set SDL_VIDEODRIVER=dummy for a headless run"
)
DIRECTIONS = ("left", "right", "up", "down")
BAR_HEIGHT = 66
MIN_WINDOW_WIDTH = 600
PROMPT_FPS = 30.0
#: While waiting out a slow frame, read the keyboard at least this often (s).
POLL_S = 0.005

BAR_COLOUR = (30, 32, 38)
TEXT_COLOUR = (235, 235, 235)
DIM_TEXT = (160, 164, 172)
ACTIVE_COLOUR = (255, 196, 0)
IDLE_ARROW = (90, 94, 104)
PAUSE_COLOUR = (80, 160, 255)


def check_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> None:
    """Refuse, in one line, to open a window where there is no display (X11/Wayland systems).

    Checked before ``pygame.display.init()``, which would otherwise fail with an SDL message
    (or, with some SDL builds, silently fall back to an offscreen driver).
    """
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat.startswith(("win", "cygwin", "darwin")):
        return  # these always have their native window system
    if not any(env.get(name) for name in DISPLAY_VARS):
        raise SoaprlError(NO_DISPLAY)


@dataclass(frozen=True)
class Frame:
    """What the window is showing, passed to the ``on_frame`` hook every frame."""

    phase: str
    """``ready``, ``step``, ``paused``, ``preference`` or ``green_light``."""
    episode: int
    """Index of the current (or just finished) episode."""
    step: int
    """Steps taken so far in that episode (the step about to be corrected, in ``step``)."""
    state: np.ndarray | None = None
    """The full state on screen (what a scripted person reacts to)."""


FrameHook = Callable[["KeyboardTeacher", Frame], None]


@dataclass(frozen=True)
class ScriptedKey:
    """One scripted key event: ``kind`` (press, release, tap) of ``action``'s key at a frame."""

    action: str
    """Keymap action whose first key is used (left, better, finish...)."""
    kind: str
    """``press`` (KEYDOWN), ``release`` (KEYUP) or ``tap`` (both in the same frame)."""
    episode: int
    """Episode index of the frame."""
    phase: str = "step"
    """Phase of the frame (see `Frame`)."""
    step: int | None = None
    """Step of the frame; None matches the first frame of that phase."""

    def matches(self, frame: Frame) -> bool:
        """True when this event belongs to ``frame``."""
        return (frame.phase == self.phase and frame.episode == self.episode
                and (self.step is None or self.step == frame.step))


class ScriptedKeys:
    """A scripted person: posts real pygame key events from the ``on_frame`` hook.

    For tests, demos and screenshots. Each event fires once, at the first frame it matches.
    """

    def __init__(self, events: Iterable[ScriptedKey | Mapping[str, Any]]) -> None:
        self.pending: list[ScriptedKey] = [
            e if isinstance(e, ScriptedKey) else ScriptedKey(**e) for e in events
        ]
        for e in self.pending:
            if e.kind not in ("press", "release", "tap"):
                raise SoaprlError(f"scripted key: kind must be press, release or tap, got {e.kind!r}")

    def __call__(self, teacher: KeyboardTeacher, frame: Frame) -> None:
        """Post the events due at ``frame``."""
        due = [e for e in self.pending if e.matches(frame)]
        for e in due:
            self.pending.remove(e)
            key = teacher.keymap.key_for(e.action)
            if e.kind in ("press", "tap"):
                pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode=""))
            if e.kind in ("release", "tap"):
                pygame.event.post(pygame.event.Event(pygame.KEYUP, key=key, mod=0, unicode=""))


class KeyboardTeacher:
    """A person teaching through a pygame window (see the module docstring).

    ``speed`` is the playback rate: each step is shown for ``dt / speed`` seconds (0.5 shows
    the cart-pole's 50 Hz at 25 steps per second). ``clock`` and ``sleep`` are injectable so
    pacing can be tested without waiting.
    """

    def __init__(
        self,
        view: TaskView,
        *,
        dt: float,
        action_dim: int,
        reward_features: RBFSpec | None = None,
        speed: float = 0.5,
        keymap: KeyMap | None = None,
        on_frame: FrameHook | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise SoaprlError(f"--speed must be a positive number, got {speed}")
        if not (math.isfinite(dt) and dt > 0) or action_dim < 1:
            raise SoaprlError("keyboard teacher: dt must be positive and action_dim >= 1")
        self.view = view
        self.dt = float(dt)
        self.action_dim = int(action_dim)
        self.reward_features = reward_features
        self.speed = float(speed)
        self.keymap = keymap or KeyMap.default()
        self.on_frame = on_frame
        self.clock = clock
        self.sleep = sleep
        self.scale = max(1, math.ceil(MIN_WINDOW_WIDTH / view.size[0]))
        self.screen: pygame.Surface | None = None
        self._font: pygame.font.Font | None = None
        self._big: pygame.font.Font | None = None
        self._task_surface: pygame.Surface | None = None
        self._state: np.ndarray | None = None
        self._w: np.ndarray | None = None
        self._need_ready = True
        self._stop_before_next = False
        self._keys = KeyState(view.directions, action_dim)
        self._paused = False
        self._deadline: float | None = None
        self.episode = 0
        self.step = 0
        self.corrections = 0
        self.last_correction: tuple[int, np.ndarray] | None = None
        self.reward_now: float | None = None
        self.reward_sum = 0.0
        self._active = np.zeros(self.action_dim, dtype=np.int8)

    # --- construction ---------------------------------------------------------------------

    @classmethod
    def for_task(
        cls,
        task: Any,
        *,
        speed: float = 0.5,
        keymap: KeyMap | str | Path | None = None,
        env_options: Mapping[str, Any] | None = None,
        on_frame: FrameHook | None = None,
    ) -> KeyboardTeacher:
        """The keyboard teacher for a [`soaprl.task.Task`][soaprl.task.Task], with its window open.

        ``env_options`` should be the teaching env's (so a longer pole is drawn longer);
        ``keymap`` a `KeyMap` or a TOML file, else `KeyMap.load`'s lookup.
        Fails in one line without a display, before anything is written.
        """
        check_display()
        keys = keymap if isinstance(keymap, KeyMap) else KeyMap.load(keymap)
        options = {**task.default_env_options, **dict(env_options or {})}
        try:
            env = task.make_env(**options, render_mode="rgb_array")
        except TypeError as exc:
            raise SoaprlError(f"bad --env option for {task.name}: {exc}") from None
        if task.keyboard_view is not None:
            view = task.keyboard_view(env)
        else:
            view = generic_view(task.name, env, task.keys or None)
        # The env decides the action size: its options may change the active joints.
        action_dim = int(np.prod(env.action_space.shape))
        teacher = cls(view, dt=task.dt, action_dim=action_dim,
                      reward_features=task.reward_features(), speed=speed, keymap=keys,
                      on_frame=on_frame)
        teacher.open()
        return teacher

    def open(self) -> None:
        """Open the window (checks for a display first)."""
        if self.screen is not None:
            return
        check_display()
        try:
            pygame.display.init()
            pygame.font.init()
            w, h = self.view.size
            self.screen = pygame.display.set_mode((w * self.scale, h * self.scale + BAR_HEIGHT))
        except pygame.error as exc:
            raise SoaprlError(f"cannot open the keyboard teacher's window: {exc}") from None
        pygame.display.set_caption(f"soaprl: teach {self.view.task}")
        self._font = pygame.font.Font(None, 22)
        self._big = pygame.font.Font(None, 30)

    def close(self) -> None:
        """Close the window."""
        if self.screen is not None:
            pygame.display.quit()
            self.screen = None

    def __enter__(self) -> KeyboardTeacher:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def env(self) -> Any:
        """The env the window draws live, which the teaching loop must step (None: any)."""
        return self.view.live_env

    # --- the Teacher protocol -------------------------------------------------------------

    def set_reward_weights(self, w: np.ndarray) -> None:
        """The current SOAP weights w, for the overlay's r(s) = w . phi(s)."""
        w = np.asarray(w, dtype=np.float64).reshape(-1)
        if self.reward_features is not None and w.shape[0] != self.reward_features.n_features:
            raise SoaprlError(f"reward weights have {w.shape[0]} entries, the reward features "
                              f"{self.reward_features.n_features}")
        self._w = w.copy()

    def start_episode(self, index: int, initial_state: np.ndarray) -> None:
        """Reset the per-episode overlay; stops here if the person chose to at the last question."""
        if self._stop_before_next:
            raise TeachingStopped(index, during_episode=False)
        self.open()
        self.episode = int(index)
        self.step = 0
        self.corrections = 0
        self.last_correction = None
        self.reward_now = None
        self.reward_sum = 0.0
        self._keys.clear()
        self._paused = False
        self._deadline = None
        self._active[:] = 0

    def correction(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Show ``state`` for one step's time and return the keys' h per action dimension."""
        state = np.asarray(state, dtype=np.float64)
        self._set_state(state)
        if self._need_ready:
            # The person gets to look at the start position before anything moves.
            self._need_ready = False
            self._ask("ready", [f"Episode {self.episode} is about to start.",
                                f"Press {self.keymap.label('continue')} to start "
                                f"({self._direction_hint()})."],
                      {"continue"})
        budget = self.dt / self.speed
        now = self.clock()
        if self._deadline is None or now - self._deadline > budget:
            self._deadline = now  # fell behind (or just started): do not rush to catch up
        self._deadline += budget
        self._keys.new_frame()
        self._render("step")
        self._hook("step")
        self._read_step_keys()
        while True:
            if self._paused:
                self._wait_paused()
                self._deadline = self.clock() + budget
            remaining = self._deadline - self.clock()
            if remaining <= 0:
                break
            self.sleep(min(remaining, POLL_S))
            self._read_step_keys()
        h = self._h()
        self._active = h
        if np.any(h):
            self.corrections += int(np.count_nonzero(h))
            self.last_correction = (self.step, h.copy())
        self.step += 1
        return h

    def preference(self, episode: Episode, previous: Episode) -> int:
        """Ask: better (+1), worse (-1) than the previous episode, or can't tell (0)."""
        k = self.keymap
        lines = [
            f"Episode {episode.index}: {self.view.outcome(episode)}, "
            f"{episode.n_corrections} corrections",
            f"(episode {previous.index}: {self.view.outcome(previous)})",
            "Better or worse than the previous episode?",
            f"[{k.label('better')}] better    [{k.label('worse')}] worse    "
            f"[{k.label('cant_tell')}] can't tell",
        ]
        answers = {"better": 1, "worse": -1, "cant_tell": 0}
        self._show_episode_end(episode)
        got = self._ask("preference", lines, {*answers, "quit"})
        if got in answers:
            return answers[got]
        # Esc or the close box: the episode is already in the session file; --resume asks again.
        raise TeachingStopped(episode.index, during_episode=False, at_question=True)

    def green_light(self, episodes: Sequence[Episode]) -> bool:
        """Ask: another episode, or finish (True: the policy is good enough)?"""
        k = self.keymap
        last = episodes[-1]
        self._show_episode_end(last)
        lines = [
            f"Episode {last.index}: {self.view.outcome(last)}, {last.n_corrections} corrections",
            f"[{k.label('continue')}] teach another episode    "
            f"[{k.label('finish')}] finish: the policy is good enough",
            f"[{k.label('quit')}] stop here and resume later",
        ]
        got = self._ask("green_light", lines, {"continue", "finish", "quit"})
        if got in ("quit", "close"):
            # The episode is kept (the loop commits it); the session stops before the next.
            self._stop_before_next = True
            return False
        return got == "finish"

    def _show_episode_end(self, episode: Episode) -> None:
        # A resumed session asks an open question before anything was drawn: show where the
        # episode ended under it.
        if self._task_surface is None and episode.length:
            self.open()
            self.episode = episode.index
            self._set_state(np.asarray(episode.states[-1], dtype=np.float64))

    # --- drawing --------------------------------------------------------------------------

    def show(self, state: np.ndarray, phase: str = "step") -> None:
        """Draw ``state`` with the overlay now, without waiting (screenshots, tests)."""
        self.open()
        self._set_state(np.asarray(state, dtype=np.float64))
        self._render(phase)

    def snapshot(self) -> np.ndarray:
        """The window's pixels, (height, width, 3) uint8."""
        if self.screen is None:
            raise SoaprlError("the keyboard teacher's window is not open")
        return np.ascontiguousarray(pygame.surfarray.array3d(self.screen).swapaxes(0, 1))

    def _set_state(self, state: np.ndarray) -> None:
        image = np.ascontiguousarray(self.view.draw(state)[:, :, :3].swapaxes(0, 1))
        surface = pygame.surfarray.make_surface(image)
        if self.scale != 1:
            w, h = self.view.size
            surface = pygame.transform.scale(surface, (w * self.scale, h * self.scale))
        self._task_surface = surface
        self._state = state
        self.reward_now = None
        if self._w is not None and self.reward_features is not None:
            self.reward_now = float(self._w @ self.reward_features(self.view.observe(state)))
            self.reward_sum += self.reward_now

    def _render(self, phase: str, lines: Sequence[str] = ()) -> None:
        assert self.screen is not None and self._font is not None and self._big is not None
        screen = self.screen
        screen.fill(BAR_COLOUR)
        if self._task_surface is not None:
            screen.blit(self._task_surface, (0, 0))
        width, height = screen.get_size()
        top = height - BAR_HEIGHT
        self._draw_arrows(width, top)
        self._draw_bar(top)
        if phase == "paused":
            lines = [f"Paused: {self.keymap.label('pause')} resumes, "
                     f"{self.keymap.label('quit')} ends the session."]
        if lines:
            self._draw_prompt(lines, width, top)
        pygame.display.flip()

    def _draw_bar(self, top: int) -> None:
        assert self.screen is not None and self._font is not None
        if self.last_correction is None:
            last = "none"
        else:
            t, h = self.last_correction
            last = f"{self._describe(h)} at step {t}"
        reward = ("SOAP reward w·φ(s): none yet" if self.reward_now is None else
                  f"SOAP reward w·φ(s) {self.reward_now:+.3f}  (episode sum {self.reward_sum:+.2f})")
        rows = [
            (f"episode {self.episode}   step {self.step}   corrections {self.corrections}   "
             f"last correction {last}", TEXT_COLOUR),
            (f"{reward}   speed {self.speed:g}x", TEXT_COLOUR),
            (f"{self._direction_hint()}   {self.keymap.label('pause')} pause   "
             f"{self.keymap.label('quit')} end", DIM_TEXT),
        ]
        for i, (text, colour) in enumerate(rows):
            self.screen.blit(self._font.render(text, True, colour), (8, top + 5 + 20 * i))

    def _draw_arrows(self, width: int, top: int) -> None:
        # Arrow heads at the picture's edges light up while their key's correction is on.
        assert self.screen is not None
        mid_x, mid_y, r = width // 2, top // 2, 14
        tips = {
            "left": [(6, mid_y), (6 + r, mid_y - r), (6 + r, mid_y + r)],
            "right": [(width - 6, mid_y), (width - 6 - r, mid_y - r), (width - 6 - r, mid_y + r)],
            "up": [(mid_x, 6), (mid_x - r, 6 + r), (mid_x + r, 6 + r)],
            "down": [(mid_x, top - 6), (mid_x - r, top - 6 - r), (mid_x + r, top - 6 - r)],
        }
        for direction, (dim, sign) in self.view.directions.items():
            if dim >= self.action_dim:
                continue
            on = self._active[dim] == sign
            pygame.draw.polygon(self.screen, ACTIVE_COLOUR if on else IDLE_ARROW, tips[direction],
                                0 if on else 2)

    def _draw_prompt(self, lines: Sequence[str], width: int, top: int) -> None:
        assert self.screen is not None and self._big is not None and self._font is not None
        box_h = 24 + 30 * len(lines)
        box = pygame.Surface((width - 40, box_h), pygame.SRCALPHA)
        box.fill((20, 22, 28, 225))
        self.screen.blit(box, (20, (top - box_h) // 2))
        y = (top - box_h) // 2 + 14
        for i, text in enumerate(lines):
            font = self._big if i == 0 or len(lines) == 1 else self._font
            img = font.render(text, True, TEXT_COLOUR if i == 0 else ACTIVE_COLOUR)
            self.screen.blit(img, ((width - img.get_width()) // 2, y))
            y += 30

    def _describe(self, h: np.ndarray) -> str:
        # In the words of the keys (left, up...), which is how the person thinks of it.
        words = [d for d in DIRECTIONS
                 if d in self.view.directions
                 and 0 <= self.view.directions[d][0] < self.action_dim
                 and h[self.view.directions[d][0]] == self.view.directions[d][1]]
        return " + ".join(words) + f" (h = {_signs(h)})"

    def _direction_hint(self) -> str:
        parts = []
        for axis, (a, b) in (("horizontal", ("left", "right")), ("vertical", ("up", "down"))):
            dims = [self.view.directions[d][0] for d in (a, b) if d in self.view.directions]
            if dims and all(d < self.action_dim for d in dims) and axis in self.view.hints:
                parts.append(f"{self.keymap.label(a)}/{self.keymap.label(b)} {self.view.hints[axis]}")
        return ", ".join(parts)

    # --- keys -----------------------------------------------------------------------------

    def _hook(self, phase: str) -> None:
        if self.on_frame is not None:
            self.on_frame(self, Frame(phase, self.episode, self.step, self._state))

    def _events(self) -> list[tuple[str, str | None]]:
        """("down" | "up", action) per key event, ("close", None) for the window's close box."""
        out: list[tuple[str, str | None]] = []
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                out.append(("close", None))
            elif event.type in (pygame.KEYDOWN, pygame.KEYUP):
                action = self.keymap.action_of(event.key)
                if action is not None:
                    out.append(("down" if event.type == pygame.KEYDOWN else "up", action))
            elif event.type == pygame.WINDOWFOCUSLOST:
                # The KEYUP of a key held while focus leaves never arrives: drop held keys.
                self._keys.held.clear()
        return out

    def _read_step_keys(self) -> None:
        for kind, action in self._events():
            if kind == "close" or (kind == "down" and action == "quit"):
                raise TeachingStopped(self.episode, during_episode=True)
            if action in DIRECTIONS:
                if kind == "down":
                    self._keys.down(action)  # a tap shorter than a frame still counts
                else:
                    self._keys.up(action)
            elif kind == "down" and action == "pause":
                self._paused = not self._paused

    def _wait_paused(self) -> None:
        while self._paused:
            self._render("paused")
            self._hook("paused")
            self._read_step_keys()
            self.sleep(1.0 / PROMPT_FPS)
        # Keys tapped while paused do not correct the step shown when the pause ends.
        self._keys.new_frame()

    def _ask(self, phase: str, lines: Sequence[str], allowed: set[str]) -> str:
        """Show ``lines`` over the last picture until a key of ``allowed`` (or close) comes."""
        while True:
            self._render(phase, lines)
            self._hook(phase)
            for kind, action in self._events():
                if kind == "close":
                    if phase == "ready":
                        raise TeachingStopped(self.episode, during_episode=True)
                    return "close"
                if action in DIRECTIONS:
                    if kind == "down":
                        self._keys.held.add(action)
                    else:
                        self._keys.up(action)
                elif kind == "down" and action == "quit" and phase == "ready":
                    raise TeachingStopped(self.episode, during_episode=True)
                elif kind == "down" and action in allowed:
                    return str(action)
            self.sleep(1.0 / PROMPT_FPS)

    def _h(self) -> np.ndarray:
        return self._keys.h()


def _signs(h: np.ndarray) -> str:
    text = ", ".join(f"{int(v):+d}" if v else "0" for v in h)
    return text if h.shape[0] == 1 else f"({text})"
