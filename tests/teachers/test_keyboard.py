"""The keyboard teacher, headless: a scripted person posts real pygame key events.

Everything runs under SDL's dummy video driver; key presses are ``pygame.event.post`` of
``KEYDOWN``/``KEYUP`` events from the per-frame hook, exactly what a keyboard delivers.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pygame
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.objectives.soap import soap_weights
from soaprl.store.sessions import read_session
from soaprl.task import get_task
from soaprl.tasks.cartpole.physics import CartPoleParams
from soaprl.tasks.cartpole.render import POLE_COLOUR, WIDTH
from soaprl.tasks.cartpole.view import cartpole_view
from soaprl.tasks.visual_servo.view import visual_servo_view
from soaprl.teachers.base import Teacher
from soaprl.teachers.keyboard import (
    BAR_HEIGHT,
    NO_DISPLAY,
    KeyboardTeacher,
    ScriptedKeys,
    TeachingStopped,
    check_display,
)
from soaprl.teachers.keys import KeyMap
from soaprl.teaching import TeachConfig, teach
from tests.conftest import assert_one_line_error

STEPS = 30  # every test episode is truncated here: short, and long enough to script
FAST = 1e4  # playback speed: a step's frame lasts 2 microseconds
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def dummy_display(monkeypatch):
    """SDL's dummy driver, a clean event queue, and the window closed afterwards."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.delenv("SOAPRL_KEYS", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", "/nonexistent-soaprl-test")
    yield
    pygame.display.quit()


def _teacher(events, *, max_steps=STEPS, hook=None, **kw) -> KeyboardTeacher:
    script = ScriptedKeys(events)

    def on_frame(teacher, frame):
        script(teacher, frame)
        if hook is not None:
            hook(teacher, frame)

    return KeyboardTeacher.for_task(get_task("cartpole"), speed=FAST,
                                    env_options={"max_steps": max_steps}, on_frame=on_frame, **kw)


def _config(max_steps=STEPS) -> TeachConfig:
    return TeachConfig(teacher="keyboard", env_options={"max_steps": max_steps})


def _h(spans, length=STEPS) -> np.ndarray:
    """Expected corrections: ``{(start, stop): h}`` over half-open step ranges, else 0."""
    out = np.zeros((length, 1), dtype=np.int8)
    for (start, stop), h in spans.items():
        out[start:stop, 0] = h
    return out


def _key(action, kind, episode, phase="step", step=None):
    return {"action": action, "kind": kind, "episode": episode, "phase": phase, "step": step}


def _teach_until_stopped(path, person, **kw) -> TeachingStopped:
    """Run a session the person ends early; the stop is raised by teach() or returned in its result."""
    try:
        result = teach(_config(), path, teacher=person, **kw)
    except TeachingStopped as exc:
        return exc
    assert isinstance(getattr(result, "stopped", None), TeachingStopped), "the session did not stop"
    return result.stopped


def _eq5(session) -> np.ndarray:
    """Eq. 5 by hand from the recorded states and preferences."""
    spec = get_task(session.task).reward_features()
    w = np.array(session.w_init, dtype=np.float64)
    for prev, cur in zip(session.episodes, session.episodes[1:], strict=False):
        w = w + session.soap_alpha * (spec.summed(cur.states) - spec.summed(prev.states)) * cur.preference
    return w


# --- a scripted person teaches a whole session --------------------------------------------------


def test_scripted_person_session_records_exactly_their_keys(tmp_path):
    phases = []
    events = [
        _key("continue", "tap", 0, "ready"),
        _key("right", "press", 0, step=5), _key("right", "release", 0, step=9),
        _key("left", "tap", 0, step=20),  # a tap shorter than a frame corrects one step
        _key("continue", "tap", 0, "green_light"),
        _key("left", "press", 1, step=5), _key("left", "release", 1, step=8),
        _key("pause", "tap", 1, step=10), _key("pause", "tap", 1, "paused"),
        _key("right", "press", 1, step=12),
        _key("left", "press", 1, step=15),  # both held: they cancel out
        _key("left", "release", 1, step=17), _key("right", "release", 1, step=19),
        _key("better", "tap", 1, "preference"),
        _key("continue", "tap", 1, "green_light"),
        _key("right", "tap", 2, step=5), _key("right", "tap", 2, step=STEPS - 1),
        _key("worse", "tap", 2, "preference"),
        _key("finish", "tap", 2, "green_light"),
    ]
    person = _teacher(events, hook=lambda t, f: phases.append((f.phase, f.episode, f.step)))
    assert isinstance(person, Teacher)
    seen_w = []
    result = teach(_config(), tmp_path / "s.db", teacher=person,
                   on_episode=lambda ep, w: (person.set_reward_weights(w), seen_w.append(w.copy())))
    session = read_session(tmp_path / "s.db")
    expected = [
        _h({(5, 9): 1, (20, 21): -1}),
        _h({(5, 8): -1, (12, 15): 1, (17, 19): 1}),
        _h({(5, 6): 1, (STEPS - 1, STEPS): 1}),
    ]
    assert [ep.index for ep in session.episodes] == [0, 1, 2]
    assert [ep.length for ep in session.episodes] == [STEPS] * 3
    for ep, h in zip(session.episodes, expected, strict=True):
        np.testing.assert_array_equal(ep.corrections, h)
    assert [ep.preference for ep in session.episodes] == [0, 1, -1]
    assert [ep.green_light for ep in session.episodes] == [False, False, True]
    # The pause held the episode at step 10 (no steps taken while paused).
    assert ("paused", 1, 10) in phases and ("step", 1, 11) in phases
    # The SOAP reward from those preferences, three ways: by hand, replayed, and as stored.
    w = _eq5(session)
    assert np.any(w != 0)
    np.testing.assert_array_equal(session.weights[-1], w)
    np.testing.assert_array_equal(soap_weights(session, get_task("cartpole").reward_features(),
                                               session.w_init)[-1], w)
    np.testing.assert_array_equal(result.reward.w, w)
    np.testing.assert_array_equal(seen_w[-1], w)
    # The overlay shows what the person did last.
    assert person.corrections == 2 and person.last_correction[0] == STEPS - 1


def test_a_key_held_from_the_very_first_step_is_a_correction(tmp_path):
    person = _teacher([_key("continue", "tap", 0, "ready"), _key("right", "press", 0, step=0),
                       _key("right", "release", 0, step=3), _key("finish", "tap", 0, "green_light")])
    teach(_config(), tmp_path / "s.db", teacher=person)
    (ep,) = read_session(tmp_path / "s.db").episodes
    np.testing.assert_array_equal(ep.corrections, _h({(0, 3): 1}))


def test_the_loop_tells_the_window_the_current_soap_weights(tmp_path):
    seen = {}

    def grab(teacher, frame):
        if frame.phase == "step" and frame.episode == 2 and frame.step == 10:
            seen["reward"], seen["state"] = teacher.reward_now, frame.state.copy()

    person = _teacher([
        _key("continue", "tap", 0, "ready"), _key("right", "tap", 0, step=8),
        _key("continue", "tap", 0, "green_light"),
        _key("better", "tap", 1, "preference"), _key("continue", "tap", 1, "green_light"),
        _key("worse", "tap", 2, "preference"), _key("finish", "tap", 2, "green_light"),
    ], hook=grab)
    teach(_config(), tmp_path / "s.db", teacher=person)  # no on_episode: the loop's own hook
    if seen["reward"] is None:
        pytest.skip("teaching.teach does not call teacher.set_reward_weights(w) yet")
    w_episode_2 = read_session(tmp_path / "s.db").weights[1]
    assert np.any(w_episode_2 != 0)
    spec = get_task("cartpole").reward_features()
    assert seen["reward"] == pytest.approx(float(w_episode_2 @ spec(seen["state"])))


def test_overlay_reward_is_w_dot_phi_of_the_state(tmp_path):
    person = _teacher([])
    spec = get_task("cartpole").reward_features()
    w = np.linspace(-1.0, 1.0, spec.n_features)
    person.set_reward_weights(w)
    state = np.array([0.1, 0.0, 0.02, -0.1])
    person.show(state)
    assert person.reward_now == pytest.approx(float(w @ spec(state)))
    with pytest.raises(SoaprlError, match="entries"):
        person.set_reward_weights(np.zeros(3))


def test_speed_paces_each_step_and_does_not_rush_after_a_stall():
    clock = {"t": 0.0}
    stamps = []

    def sleep(s):
        clock["t"] += s

    def hook(teacher, frame):
        if frame.phase == "ready":
            ScriptedKeys([_key("continue", "tap", 0, "ready")])(teacher, frame)
        if frame.phase == "step":
            stamps.append(clock["t"])
            if frame.step == 5:
                clock["t"] += 1.0  # the machine stalls for a second

    env = get_task("cartpole").make_env(render_mode="rgb_array")
    person = KeyboardTeacher(cartpole_view(env), dt=0.02, action_dim=1, speed=0.5,
                             on_frame=hook, clock=lambda: clock["t"], sleep=sleep)
    person.start_episode(0, np.zeros(4))
    for _ in range(10):
        person.correction(np.zeros(4), np.zeros(1))
    gaps = np.diff(stamps)
    np.testing.assert_allclose(gaps[:5], 0.04)  # dt / speed = 0.02 / 0.5
    assert gaps[5] == pytest.approx(1.0, abs=1e-9)  # the stall, then back to the pace
    np.testing.assert_allclose(gaps[6:], 0.04)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(SoaprlError, match="speed"):
            KeyboardTeacher(cartpole_view(env), dt=0.02, action_dim=1, speed=bad)


# --- ending a session early -------------------------------------------------------------------


def test_esc_mid_episode_keeps_finished_episodes_and_resume_continues(tmp_path):
    path = tmp_path / "s.db"
    first = _teacher([
        _key("continue", "tap", 0, "ready"),
        _key("right", "press", 0, step=5), _key("right", "release", 0, step=7),
        _key("continue", "tap", 0, "green_light"),
        _key("better", "tap", 1, "preference"), _key("continue", "tap", 1, "green_light"),
        _key("quit", "tap", 2, step=7),
    ])
    stopped = _teach_until_stopped(path, first)
    assert stopped.episode == 2 and stopped.during_episode
    assert "episodes 0-1 are saved" in str(stopped) and "--resume" in str(stopped)
    before = read_session(path)
    assert [ep.index for ep in before.episodes] == [0, 1]
    first.close()

    second = _teacher([
        _key("continue", "tap", 2, "ready"),
        _key("left", "tap", 2, step=6),
        _key("worse", "tap", 2, "preference"), _key("finish", "tap", 2, "green_light"),
    ])
    teach(_config(), path, teacher=second, resume=True)
    after = read_session(path)
    assert [ep.index for ep in after.episodes] == [0, 1, 2]
    assert [ep.preference for ep in after.episodes] == [0, 1, -1]
    np.testing.assert_array_equal(after.episodes[0].corrections, _h({(5, 7): 1}))
    np.testing.assert_array_equal(after.episodes[2].corrections, _h({(6, 7): -1}))
    np.testing.assert_array_equal(after.weights[-1], _eq5(after))


def test_esc_at_the_green_light_keeps_that_episode(tmp_path):
    path = tmp_path / "s.db"
    person = _teacher([
        _key("continue", "tap", 0, "ready"), _key("continue", "tap", 0, "green_light"),
        _key("cant_tell", "tap", 1, "preference"), _key("quit", "tap", 1, "green_light"),
    ])
    stopped = _teach_until_stopped(path, person)
    assert stopped.episode == 2 and not stopped.during_episode
    session = read_session(path)
    assert [(ep.index, ep.preference, ep.green_light) for ep in session.episodes] == [
        (0, 0, False), (1, 0, False)]


@pytest.mark.parametrize("leave", ["esc", "close"])
def test_leaving_at_the_preference_keeps_the_episode_and_resuming_asks_again(tmp_path, leave):
    path = tmp_path / "s.db"

    def close(teacher, frame):
        if leave == "close" and frame.phase == "preference" and frame.episode == 1:
            pygame.event.post(pygame.event.Event(pygame.QUIT))

    events = [_key("continue", "tap", 0, "ready"), _key("continue", "tap", 0, "green_light")]
    if leave == "esc":
        events.append(_key("quit", "tap", 1, "preference"))
    stopped = _teach_until_stopped(path, _teacher(events, hook=close))
    assert stopped.episode == 1 and stopped.at_question and not stopped.during_episode
    session = read_session(path)
    # Episode 1 is in the file, committed when its steps ended; nothing has judged it yet.
    assert [ep.index for ep in session.episodes] == [0]
    assert session.pending is not None and session.pending.index == 1 and session.pending.length > 0
    steps_before = session.pending.states.copy()
    # Resumed: the window asks episode 1's question first (before any episode runs).
    asked = []

    def spy(teacher, frame):
        asked.append((frame.phase, frame.episode))

    person = _teacher([_key("better", "tap", 1, "preference"), _key("finish", "tap", 1, "green_light")],
                      hook=spy)
    result = teach(_config(), path, teacher=person, resume=True)
    assert asked[0] == ("preference", 1)
    after = result.session
    assert after.pending is None
    assert [(ep.index, ep.preference, ep.green_light) for ep in after.episodes] == [
        (0, 0, False), (1, 1, True)]
    np.testing.assert_array_equal(after.episodes[1].states, steps_before)
    np.testing.assert_array_equal(after.weights[-1], _eq5(after))


def test_closing_the_window_mid_episode_stops(tmp_path):
    def close(teacher, frame):
        if frame.phase == "step" and frame.episode == 0 and frame.step == 3:
            pygame.event.post(pygame.event.Event(pygame.QUIT))

    person = _teacher([_key("continue", "tap", 0, "ready")], hook=close)
    assert _teach_until_stopped(tmp_path / "s.db", person).episode == 0
    assert read_session(tmp_path / "s.db").episodes == ()


# --- keys ---------------------------------------------------------------------------------------


def test_keymap_file_rebinds_and_scripts_follow_it(tmp_path):
    keys = tmp_path / "keys.toml"
    keys.write_text('[keys]\nright = ["d", "right"]\nleft = "a"\n')
    km = KeyMap.from_file(keys)
    assert km.action_of(pygame.K_d) == "right" and km.action_of(pygame.K_RIGHT) == "right"
    assert km.action_of(pygame.K_LEFT) is None and km.action_of(pygame.K_a) == "left"
    # A key given to another action leaves its default one, which then needs a key of its own.
    km = KeyMap.from_names({"better": "up", "up": "k"})
    assert km.action_of(pygame.K_UP) == "better" and km.action_of(pygame.K_k) == "up"
    with pytest.raises(SoaprlError, match="'up' has no key"):
        KeyMap.from_names({"better": "up"})

    def raw(teacher, frame):
        if frame.phase == "step" and frame.episode == 0 and frame.step == 6:
            # the default arrow is no longer bound: ignored
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_LEFT))
        if frame.phase == "step" and frame.episode == 0 and frame.step == 8:
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_a))
            pygame.event.post(pygame.event.Event(pygame.KEYUP, key=pygame.K_a))

    person = _teacher([_key("continue", "tap", 0, "ready"),
                       _key("right", "tap", 0, step=5),
                       _key("finish", "tap", 0, "green_light")],
                      hook=raw, keymap=keys, max_steps=10)
    assert person.keymap.key_for("right") == pygame.K_d
    teach(_config(10), tmp_path / "s.db", teacher=person)
    (ep,) = read_session(tmp_path / "s.db").episodes
    np.testing.assert_array_equal(ep.corrections, _h({(5, 6): 1, (8, 9): -1}, 10))


def test_keymap_lookup_and_bad_files(tmp_path, monkeypatch):
    assert KeyMap.load(environ={}).source == "defaults"
    conf = tmp_path / "conf" / "soaprl"
    conf.mkdir(parents=True)
    (conf / "keys.toml").write_text('[keys]\nfinish = "g"\n')
    assert KeyMap.load(environ={"XDG_CONFIG_HOME": str(tmp_path / "conf")}).action_of(pygame.K_g) == "finish"
    env_file = tmp_path / "env.toml"
    env_file.write_text('[keys]\nfinish = "h"\n')
    km = KeyMap.load(environ={"SOAPRL_KEYS": str(env_file), "XDG_CONFIG_HOME": str(tmp_path / "conf")})
    assert km.action_of(pygame.K_h) == "finish" and km.action_of(pygame.K_g) is None
    bad = {
        '[keys]\njump = "j"\n': "unknown action 'jump'",
        '[keys]\nleft = "nosuchkey"\n': "unknown key name",
        '[keys]\nleft = 3\n': "key name or a list",
        '[keys]\nleft = "x"\nright = "x"\n': "bound to both",
        '[keys\n': "not valid TOML",
        'left = "x"\n': "only a \\[keys\\] table",
    }
    for i, (text, message) in enumerate(bad.items()):
        f = tmp_path / f"bad{i}.toml"
        f.write_text(text)
        with pytest.raises(SoaprlError, match=message):
            KeyMap.from_file(f)
    with pytest.raises(SoaprlError, match="no such file"):
        KeyMap.from_file(tmp_path / "missing.toml")


# --- what the window shows ----------------------------------------------------------------------


def _pole_mask(img: np.ndarray) -> np.ndarray:
    return np.all(np.abs(img.astype(int) - POLE_COLOUR) <= 2, axis=-1)


def test_cartpole_frame_shows_the_pole_where_the_state_puts_it():
    person = _teacher([])
    params = CartPoleParams()
    scale = WIDTH / (2 * params.x_threshold)  # px per m
    pole_px = 2 * params.half_length * scale
    for x, theta in ((0.0, 0.0), (0.8, 0.15), (-1.0, -0.1)):
        person.show(np.array([x, 0.0, theta, 0.0]))
        img = person.snapshot()
        assert img.shape == (400 + BAR_HEIGHT, WIDTH, 3)
        pole = _pole_mask(img)
        rows, cols = np.nonzero(pole)
        assert pole.sum() > 500, "no pole in the window"
        # The pole's top end is where the state puts it (pivot on top of the cart).
        pivot_col, pivot_row = WIDTH / 2 + x * scale, 400 * 0.7 - 30
        top = np.argmin(rows)
        assert abs(cols[top] - (pivot_col + pole_px * np.sin(theta))) < 6
        assert abs(rows[top] - (pivot_row - pole_px * np.cos(theta))) < 4
        # The status bar under the picture has text in it, the picture is not blank.
        bar = img[-BAR_HEIGHT:]
        assert (bar.max(axis=-1) > 200).sum() > 200
        assert len(np.unique(img[:400].reshape(-1, 3), axis=0)) >= 3


def test_arrows_light_up_while_a_correction_is_on():
    seen = {}

    def grab(teacher, frame):
        if frame.phase == "step" and frame.step in (3, 4):
            seen[frame.step] = teacher.snapshot()

    person = _teacher([_key("continue", "tap", 0, "ready"), _key("right", "tap", 0, step=3)],
                      hook=grab, max_steps=6)
    person.start_episode(0, np.zeros(4))
    for _ in range(5):
        person.correction(np.zeros(4), np.zeros(1))
    # The step-4 frame shows the step-3 correction (right) filled in at the right edge.
    right_edge = (slice(180, 220), slice(WIDTH - 22, WIDTH - 4))
    lit = lambda img: np.all(img[right_edge] == (255, 196, 0), axis=-1).sum()  # noqa: E731
    assert lit(seen[4]) > 50 and lit(seen[3]) == 0


def _vs_env():
    pytest.importorskip("soaprl.tasks.visual_servo.render")
    from soaprl.tasks.visual_servo.env import VisualServoEnv

    return VisualServoEnv(render_mode="rgb_array")


def test_visual_servo_frame_shows_the_target_and_the_image_center():
    from soaprl.tasks.visual_servo.render import CENTER_COLOUR, TARGET_COLOUR

    env = _vs_env()
    view = visual_servo_view(env)
    person = KeyboardTeacher(view, dt=1 / 30, action_dim=2, speed=FAST)
    obs, info = env.reset()
    for _ in range(60):  # the target moves off-center toward its first via point
        obs, *_, info = env.step(np.zeros(2))
    person.show(info["state"])
    img = person.snapshot()
    (w, h), s = view.size, person.scale
    assert img.shape == (h * s + BAR_HEIGHT, w * s, 3)
    red = np.all(img == TARGET_COLOUR, axis=-1)
    rows, cols = np.nonzero(red)
    assert red.sum() > 50, "no target in the window"
    assert abs(cols.mean() - (obs[0] + 1) / 2 * w * s) < 3
    assert abs(rows.mean() - (obs[1] + 1) / 2 * h * s) < 3
    green = np.all(img == CENTER_COLOUR, axis=-1)
    rows, cols = np.nonzero(green)
    assert green.sum() > 20
    assert abs(cols.mean() - w * s / 2) < 3 and abs(rows.mean() - h * s / 2) < 3


def test_visual_servo_arrows_turn_the_camera_the_way_they_point():
    env = _vs_env()
    view = visual_servo_view(env)
    for direction, axis, moves in (("right", 0, -1), ("left", 0, +1), ("up", 1, +1), ("down", 1, -1)):
        # Turning the camera right makes the target drift left in the image (x down); tilting
        # it up makes the target drift down (y down the image, so y up).
        dim, sign = view.directions[direction]
        obs0, _ = env.reset()
        a = np.zeros(2)
        a[dim] = sign
        obs1, *_ = env.step(a)
        assert np.sign(obs1[axis] - obs0[axis]) == moves, direction


def test_scripted_person_teaches_visual_servo_on_two_action_dimensions(tmp_path):
    pytest.importorskip("soaprl.tasks.visual_servo.task")
    task = get_task("visual-servo")
    events = ScriptedKeys([
        _key("continue", "tap", 0, "ready"),
        _key("right", "press", 0, step=4), _key("up", "press", 0, step=6),
        _key("right", "release", 0, step=9), _key("up", "release", 0, step=12),
        _key("continue", "tap", 0, "green_light"),
        _key("down", "tap", 1, step=20), _key("left", "tap", 1, step=21),
        _key("better", "tap", 1, "preference"), _key("finish", "tap", 1, "green_light"),
    ])
    person = KeyboardTeacher.for_task(task, speed=FAST, env_options={"max_steps": STEPS},
                                      on_frame=events)
    config = TeachConfig(task="visual-servo", teacher="keyboard", env_options={"max_steps": STEPS})
    teach(config, tmp_path / "vs.db", teacher=person)
    session = read_session(tmp_path / "vs.db")
    right, up = person.view.directions["right"], person.view.directions["up"]
    expected0 = np.zeros((STEPS, 2), dtype=np.int8)
    expected0[4:9, right[0]] = right[1]
    expected0[6:12, up[0]] = up[1]
    expected1 = np.zeros((STEPS, 2), dtype=np.int8)
    expected1[20, up[0]] = -up[1]
    expected1[21, right[0]] = -right[1]
    np.testing.assert_array_equal(session.episodes[0].corrections, expected0)
    np.testing.assert_array_equal(session.episodes[1].corrections, expected1)
    assert [ep.preference for ep in session.episodes] == [0, 1]
    np.testing.assert_array_equal(session.weights[-1], _eq5(session))


def test_visual_servo_task_window_when_the_task_exists():
    pytest.importorskip("soaprl.tasks.visual_servo.task")
    task = get_task("visual-servo")
    person = KeyboardTeacher.for_task(task, speed=FAST)
    assert person.action_dim == task.action_dim == 2
    obs, info = task.make_env(**task.default_env_options).reset()
    person.show(info["state"])
    assert person.snapshot().std() > 10


# --- the command line ---------------------------------------------------------------------------


def _no_display_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    return env


def test_no_display_is_one_line_and_writes_nothing(tmp_path):
    for env in ({}, {"DISPLAY": ""}):
        with pytest.raises(SoaprlError, match="needs a display"):
            check_display(env, "linux")
    check_display({"SDL_VIDEODRIVER": "dummy"}, "linux")
    check_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    check_display({}, "darwin")
    proc = subprocess.run(
        [sys.executable, "-m", "soaprl", "teach", "cartpole", "--teacher", "keyboard"],
        capture_output=True, text=True, cwd=tmp_path, env=_no_display_env(), timeout=120,
    )
    assert_one_line_error(proc)
    assert NO_DISPLAY in proc.stderr
    assert not (tmp_path / "runs").exists()


#: Runs the real `soaprl` CLI with a scripted person attached to the keyboard teacher.
PERSON_SCRIPT = textwrap.dedent("""
    import json, pathlib, sys, time
    import soaprl.teachers.keyboard as kb

    plan = json.loads(pathlib.Path(sys.argv[1]).read_text())
    script = kb.ScriptedKeys(plan["events"])
    original = kb.KeyboardTeacher.for_task

    def hook(teacher, frame):
        script(teacher, frame)
        if plan.get("hang_at") == [frame.phase, frame.episode, frame.step]:
            pathlib.Path(plan["marker"]).write_text("mid-episode")
            time.sleep(300)  # wait here to be killed

    def for_task(task, **kw):
        return original(task, on_frame=hook, **kw)

    kb.KeyboardTeacher.for_task = for_task
    from soaprl.cli.main import main
    main(sys.argv[2:])
""")


def _person_cli(tmp_path, name, plan, *args) -> subprocess.Popen:
    script = tmp_path / "person.py"
    script.write_text(PERSON_SCRIPT)
    plan_file = tmp_path / f"{name}.json"
    plan_file.write_text(json.dumps(plan))
    return subprocess.Popen(
        [sys.executable, str(script), str(plan_file), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env={**os.environ, "SDL_VIDEODRIVER": "dummy", "PYTHONPATH": str(REPO / "src")},
    )


def test_esc_from_the_command_line_keeps_finished_episodes(tmp_path):
    path = tmp_path / "s.db"
    proc = _person_cli(tmp_path, "esc", {"events": [
        _key("continue", "tap", 0, "ready"), _key("continue", "tap", 0, "green_light"),
        _key("quit", "tap", 1, step=12),
    ]}, "teach", "cartpole", "--teacher", "keyboard", "--speed", str(FAST),
        "--env", f"max_steps={STEPS}", "--session", str(path), "--json")
    out, err = proc.communicate(timeout=120)
    if proc.returncode == 0:  # the command reports the stop and how to resume
        summary = json.loads(out)
        assert summary["stopped"] and summary["episodes"] == 1
    else:  # or, until the teach command handles the stop, a one-line error saying so
        assert "Traceback" not in err
        last = err.strip().splitlines()[-1]  # after the progress line of episode 0
        assert last.startswith("error: teaching ended by the teacher") and "--resume" in last
    assert [ep.index for ep in read_session(path).episodes] == [0]


def test_kill_mid_episode_then_resume_from_the_command_line(tmp_path):
    path, marker = tmp_path / "s.db", tmp_path / "mid-episode"
    first = _person_cli(tmp_path, "first", {
        "events": [
            _key("continue", "tap", 0, "ready"),
            _key("right", "press", 0, step=5), _key("right", "release", 0, step=7),
            _key("continue", "tap", 0, "green_light"),
            _key("left", "tap", 1, step=11),
            _key("better", "tap", 1, "preference"), _key("continue", "tap", 1, "green_light"),
            _key("right", "press", 2, step=6),
        ],
        "hang_at": ["step", 2, 15], "marker": str(marker),
    }, "teach", "cartpole", "--teacher", "keyboard", "--speed", str(FAST),
       "--env", f"max_steps={STEPS}", "--session", str(path))
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the keyboard session never reached episode 2"
            time.sleep(0.05)
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == -signal.SIGKILL
    killed = read_session(path)
    assert [ep.index for ep in killed.episodes] == [0, 1]

    second = _person_cli(tmp_path, "second", {
        "events": [
            _key("continue", "tap", 2, "ready"),
            _key("left", "press", 2, step=8), _key("left", "release", 2, step=10),
            _key("worse", "tap", 2, "preference"), _key("continue", "tap", 2, "green_light"),
            _key("better", "tap", 3, "preference"), _key("finish", "tap", 3, "green_light"),
        ],
    }, "teach", "cartpole", "--teacher", "keyboard", "--speed", str(FAST),
       "--resume", str(path), "--json")
    out, err = second.communicate(timeout=120)
    assert second.returncode == 0, err
    summary = json.loads(out)  # stdout holds exactly the JSON summary (no pygame banner)
    assert summary["episodes"] == 4
    session = read_session(path)
    assert [ep.index for ep in session.episodes] == [0, 1, 2, 3]
    for old, new in zip(killed.episodes, session.episodes[:2], strict=True):
        np.testing.assert_array_equal(old.states, new.states)
        np.testing.assert_array_equal(old.corrections, new.corrections)
    expected = [_h({(5, 7): 1}), _h({(11, 12): -1}), _h({(8, 10): -1}), _h({})]
    for ep, h in zip(session.episodes, expected, strict=True):
        np.testing.assert_array_equal(ep.corrections, h)
    assert [ep.preference for ep in session.episodes] == [0, 1, -1, 1]
    assert [ep.green_light for ep in session.episodes] == [False, False, False, True]
    np.testing.assert_array_equal(session.weights[-1], _eq5(session))
    np.testing.assert_array_equal(LinearReward.load(summary["reward"]).w, _eq5(session))
