"""Screenshots of the keyboard teacher's window for the docs, taken from a scripted session.

    .venv/bin/python scripts/screenshot.py            # writes docs/screenshot-*.png

A scripted person teaches a few short episodes of each task through the real teaching
loop, pressing and releasing keys (posted pygame key events, as in the tests) the way a
person watching the window would: toward where the pole leans, toward where the target is.
The window is saved at chosen moments. It runs under SDL's dummy video driver, so it needs
no display; the pictures are the pixels a real window shows. Everything is deterministic
(fixed start states, no randomness), so the pictures only change when the code does.
Session files go to a temporary directory and are thrown away.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

REPO = Path(__file__).resolve().parents[1]


def _cartpole_wish(state: np.ndarray) -> set[str]:
    # Push the cart under the pole: toward where it leans, judged a little ahead.
    lean = state[2] + 0.3 * state[3]
    return {"right"} if lean > 0.01 else {"left"} if lean < -0.01 else set()


def _visual_servo_wish(state: np.ndarray) -> set[str]:
    # Turn the camera toward the target (image y points down).
    x, y = state[0], state[1]
    return ({"right"} if x > 0.15 else {"left"} if x < -0.15 else set()) | (
        {"down"} if y > 0.15 else {"up"} if y < -0.15 else set())


@dataclass
class Scene:
    """A scripted session of one task and the frames to save."""

    env: dict
    """Teaching env options."""
    wish: Callable[[np.ndarray], set[str]]
    """Direction keys the person wants held in a state."""
    answers: list[str]
    """Preference answer after episodes 1, 2, ... (better, worse, cant_tell)."""
    shots: dict[str, Callable]
    """File name -> predicate on (teacher, frame): save the first frame it accepts."""
    react_every: int = 4
    """Steps between the person's looks at the window (a reaction time)."""
    saved: list[Path] = field(default_factory=list)


def _correcting(episode: int, after: int) -> Callable:
    return lambda t, f: (f.phase == "step" and f.episode == episode and f.step >= after
                         and bool(np.any(t._active)) and t.reward_now is not None)


SCENES: dict[str, Scene] = {
    "cartpole": Scene(
        env={"max_steps": 400},
        wish=_cartpole_wish,
        answers=["better", "better"],
        shots={
            "screenshot-cartpole.png": _correcting(2, 60),
            "screenshot-cartpole-question.png": lambda t, f: f.phase == "preference" and f.episode == 2,
        },
    ),
    "visual-servo": Scene(
        env={"max_steps": 300},
        wish=_visual_servo_wish,
        answers=["better", "better"],
        shots={"screenshot-visual-servo.png": _correcting(2, 100)},
    ),
}


class ReactivePerson:
    """Holds the keys ``scene.wish`` asks for, looked at every few steps; answers the questions."""

    def __init__(self, scene: Scene, out_dir: Path) -> None:
        self.scene, self.out_dir = scene, out_dir
        self.held: set[str] = set()
        self.pending = dict(scene.shots)

    def __call__(self, teacher, frame) -> None:  # noqa: ANN001
        """The ``on_frame`` hook."""
        import pygame

        for name, wanted in list(self.pending.items()):
            if wanted(teacher, frame):
                path = self.out_dir / name
                pygame.image.save(teacher.screen, str(path))
                self.scene.saved.append(path)
                del self.pending[name]

        def post(kind: int, action: str) -> None:
            pygame.event.post(pygame.event.Event(kind, key=teacher.keymap.key_for(action)))

        # The person's first look comes a moment after the start (which also keeps clear of
        # COACH's credit window, empty during the first few steps).
        first_look = 2 * self.scene.react_every
        if frame.phase == "step" and frame.step >= first_look and frame.step % self.scene.react_every == 0:
            wish = self.scene.wish(frame.state)
            for action in self.held - wish:
                post(pygame.KEYUP, action)
            for action in wish - self.held:
                post(pygame.KEYDOWN, action)
            self.held = wish
        elif frame.phase in ("ready", "preference", "green_light"):
            for action in self.held:
                post(pygame.KEYUP, action)
            self.held = set()
            if frame.phase == "ready":
                post(pygame.KEYDOWN, "continue")
            elif frame.phase == "preference":
                post(pygame.KEYDOWN, self.scene.answers[frame.episode - 1])
            else:
                last = frame.episode >= len(self.scene.answers)
                post(pygame.KEYDOWN, "finish" if last else "continue")


def capture(task_name: str, out_dir: Path) -> list[Path]:
    """Teach ``task_name`` with its scripted person; save the scene's frames under ``out_dir``."""
    from soaprl.task import get_task
    from soaprl.teachers.keyboard import KeyboardTeacher
    from soaprl.teaching import TeachConfig, teach

    scene = SCENES[task_name]
    person = ReactivePerson(scene, out_dir)
    task = get_task(task_name)
    teacher = KeyboardTeacher.for_task(task, env_options=scene.env, on_frame=person)
    # The default speed as a person sees it, on a simulated clock: no waiting for the pictures.
    clock = [0.0]
    teacher.clock = lambda: clock[0]
    teacher.sleep = lambda s: clock.__setitem__(0, clock[0] + s)
    config = TeachConfig(task=task_name, teacher="keyboard", env_options=scene.env)
    with tempfile.TemporaryDirectory() as tmp:
        result = teach(config, Path(tmp) / "session.db", teacher=teacher,
                       on_episode=lambda ep, w: teacher.set_reward_weights(w))
    teacher.close()
    lengths = [ep.length for ep in result.session.episodes]
    if person.pending:
        raise SystemExit(f"{task_name}: the scripted session (episode lengths {lengths}) never "
                         f"showed the frames for {sorted(person.pending)}")
    return scene.saved


def main(argv: list[str] | None = None) -> None:
    """Write the screenshots."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=REPO / "docs")
    parser.add_argument("--task", choices=[*SCENES, "all"], default="all")
    parser.add_argument("--display", action="store_true",
                        help="use the real display instead of SDL's dummy driver")
    args = parser.parse_args(argv)
    if not args.display:
        os.environ["SDL_VIDEODRIVER"] = "dummy"
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for name in SCENES if args.task == "all" else [args.task]:
        for path in capture(name, args.out_dir):
            print(path.relative_to(REPO) if path.is_relative_to(REPO) else path)


if __name__ == "__main__":
    sys.exit(main())
