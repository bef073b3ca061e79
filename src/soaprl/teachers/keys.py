"""The keyboard teacher's key bindings: defaults, and rebinding from a small TOML file.

A keymap names *what the person means* (``left``, ``better``, ``finish``...) and which keys
mean it; what ``left`` does to the robot (push the cart left, turn the camera left) is the
task's business (see `soaprl.teachers.keyboard`). A file only needs the actions it
rebinds::

    # ~/.config/soaprl/keys.toml
    [keys]
    left = ["a", "left"]
    right = ["d", "right"]
    better = "1"

Key names are pygame's (``pygame.key.name``): letters, digits, ``left``, ``return``,
``space``, ``escape``, ``[1]`` for the keypad...
"""

from __future__ import annotations

import os
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # keep stdout clean for --json

import numpy as np  # noqa: E402
import pygame  # noqa: E402

from soaprl.errors import SoaprlError  # noqa: E402
from soaprl.limits import load_toml  # noqa: E402

#: Every action a key can be bound to, with what it does (shown by ``describe``).
ACTIONS: dict[str, str] = {
    "left": "correct to the left (h = -1 on the horizontal action) while held",
    "right": "correct to the right (h = +1 on the horizontal action) while held",
    "up": "correct upwards (second action dimension) while held",
    "down": "correct downwards (second action dimension) while held",
    "pause": "pause / resume the episode",
    "quit": "end the session (finished episodes are kept)",
    "better": "this episode was better than the previous one",
    "worse": "this episode was worse than the previous one",
    "cant_tell": "can't tell which episode was better",
    "continue": "start the next episode",
    "finish": "finish: the policy is good enough (the green light)",
}

DEFAULT_BINDINGS: dict[str, tuple[str, ...]] = {
    "left": ("left",),
    "right": ("right",),
    "up": ("up",),
    "down": ("down",),
    "pause": ("space",),
    "quit": ("escape",),
    "better": ("b",),
    "worse": ("w",),
    "cant_tell": ("n",),
    "continue": ("return", "c"),
    "finish": ("f",),
}

#: Where a keymap is looked for when none is given: ``$SOAPRL_KEYS``, then this file under
#: ``$XDG_CONFIG_HOME`` (default ``~/.config``).
KEYS_ENV = "SOAPRL_KEYS"
CONFIG_RELPATH = Path("soaprl") / "keys.toml"


#: On-screen names of keys whose pygame names are long or unfamiliar.
SHORT_LABELS = {"escape": "Esc", "return": "Enter", "space": "Space"}


def key_code(name: str) -> int:
    """The pygame key code for a key name, or a one-line error."""
    with warnings.catch_warnings():
        # key_code works before pygame.init(); pygame still warns that it might not.
        warnings.simplefilter("ignore")
        try:
            return int(pygame.key.key_code(str(name)))
        except ValueError:
            raise SoaprlError(f"keymap: unknown key name {name!r} (use pygame key names)") from None


def key_label(code: int) -> str:
    """A short printable name of a key code (``Left``, ``Return``, ``B``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        name = pygame.key.name(code)
    return SHORT_LABELS.get(name, name.upper() if len(name) == 1 else name.title())


@dataclass(frozen=True)
class KeyMap:
    """Which key codes trigger which action; every key means at most one action."""

    bindings: Mapping[str, tuple[int, ...]]
    """Action name -> pygame key codes."""
    source: str = "defaults"
    """Where the bindings came from (a file path or ``defaults``), for messages."""

    def __post_init__(self) -> None:
        seen: dict[int, str] = {}
        for action, codes in self.bindings.items():
            if action not in ACTIONS:
                raise SoaprlError(f"keymap {self.source}: unknown action {action!r}; "
                                  f"choose from {', '.join(ACTIONS)}")
            if not codes:
                raise SoaprlError(f"keymap {self.source}: action {action!r} has no key")
            for code in codes:
                if code in seen and seen[code] != action:
                    raise SoaprlError(f"keymap {self.source}: key {key_label(code)!r} is bound to "
                                      f"both {seen[code]!r} and {action!r}")
                seen[code] = action
        missing = [a for a in ACTIONS if a not in self.bindings]
        if missing:
            raise SoaprlError(f"keymap {self.source}: no key for {', '.join(missing)}")

    @classmethod
    def default(cls) -> KeyMap:
        """The default bindings (arrows, space, Esc, B/W/N, Enter or C, F)."""
        return cls.from_names({})

    @classmethod
    def from_names(cls, overrides: Mapping[str, object], source: str = "defaults") -> KeyMap:
        """Defaults with ``overrides`` (action -> key name or list of names) applied."""
        names: dict[str, tuple[str, ...]] = dict(DEFAULT_BINDINGS)
        for action, value in overrides.items():
            if action not in ACTIONS:
                raise SoaprlError(f"keymap {source}: unknown action {action!r}; "
                                  f"choose from {', '.join(ACTIONS)}")
            items = [value] if isinstance(value, str) else value
            if not isinstance(items, list | tuple) or not all(isinstance(v, str) for v in items):
                raise SoaprlError(f"keymap {source}: {action} must be a key name or a list of them")
            names[action] = tuple(items)
        # A key given to an action in the file leaves the default action that had it, so
        # `left = "b"` moves B off `better` instead of being refused as a clash.
        taken = {key_code(n): a for a, v in overrides.items()
                 for n in ([v] if isinstance(v, str) else v)}
        bindings = {
            action: tuple(c for c in (key_code(n) for n in keys)
                          if action in overrides or c not in taken)
            for action, keys in names.items()
        }
        return cls(bindings, source)

    @classmethod
    def from_file(cls, path: str | Path) -> KeyMap:
        """Defaults with the ``[keys]`` table of a TOML file applied."""
        path = Path(path)
        try:
            data = load_toml(path.read_text(encoding="utf-8"), f"keymap {path}")
        except FileNotFoundError:
            raise SoaprlError(f"keymap {path}: no such file") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise SoaprlError(f"keymap {path}: not valid TOML ({exc})") from None
        keys = data.get("keys", {})
        unknown = set(data) - {"keys"}
        if unknown or not isinstance(keys, dict):
            raise SoaprlError(f"keymap {path}: expected only a [keys] table")
        return cls.from_names(keys, str(path))

    @classmethod
    def load(cls, path: str | Path | None = None,
             environ: Mapping[str, str] | None = None) -> KeyMap:
        """``path``, else ``$SOAPRL_KEYS``, else the user config file if it exists, else defaults."""
        env = os.environ if environ is None else environ
        if path is not None:
            return cls.from_file(path)
        if env.get(KEYS_ENV):
            return cls.from_file(env[KEYS_ENV])
        config_home = Path(env.get("XDG_CONFIG_HOME") or Path.home() / ".config")
        candidate = config_home / CONFIG_RELPATH
        return cls.from_file(candidate) if candidate.is_file() else cls.default()

    def action_of(self, code: int) -> str | None:
        """The action a key code triggers, if any."""
        for action, codes in self.bindings.items():
            if code in codes:
                return action
        return None

    def key_for(self, action: str) -> int:
        """The first key bound to ``action`` (what scripts press)."""
        return self.bindings[action][0]

    def label(self, action: str) -> str:
        """The keys of ``action`` for on-screen hints, e.g. ``Return/C``."""
        return "/".join(key_label(c) for c in self.bindings[action])


class KeyState:
    """Which direction keys are down, as key events arrive: the correction h they mean.

    The one place a person's keys become h, whatever carries them (the pygame window's
    events, a browser's keydown/keyup over a socket): a held key corrects every frame it is
    down; a tap shorter than a frame still counts on the frame it came in; opposite keys
    cancel. ``directions`` maps a direction (``left``...) to (action dimension, sign).
    `lag` is how many steps late the latest key event came (a browser's: the frame it
    was given on is older than the step it arrives at); COACH credits from that frame.
    """

    def __init__(self, directions: Mapping[str, tuple[int, int]], action_dim: int) -> None:
        self.directions = dict(directions)
        self.action_dim = int(action_dim)
        self.held: set[str] = set()
        self.pressed: set[str] = set()
        self.lag = 0

    def down(self, action: str, lag: int = 0) -> None:
        """A direction key went down (``lag`` steps before the step it is applied to)."""
        self.held.add(action)
        self.pressed.add(action)
        self.lag = int(lag)

    def up(self, action: str, lag: int = 0) -> None:
        """A direction key came up."""
        self.held.discard(action)
        self.lag = int(lag)

    def new_frame(self) -> None:
        """A new frame is on show: forget taps of the last one."""
        self.pressed.clear()

    def clear(self) -> None:
        """Forget every key (a new episode, focus lost)."""
        self.held.clear()
        self.pressed.clear()
        self.lag = 0

    def h(self) -> np.ndarray:
        """h per action dimension (int8) for the frame on show."""
        h = np.zeros(self.action_dim, dtype=np.int64)
        for direction in self.held | self.pressed:
            dim, sign = self.directions.get(direction, (-1, 0))
            if 0 <= dim < self.action_dim:
                h[dim] += sign
        # Opposite keys together cancel out.
        return np.clip(h, -1, 1).astype(np.int8)
