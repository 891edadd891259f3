"""Where the model's high-level command comes from: the route (default), a text instruction, or a VLM.

The paper feeds a command from a vision-language model; here a `CommandProvider` stands in that
slot. `SceneCommandProvider` returns the loader's route-derived `scene.command`;
`TextCommandProvider` maps a short instruction to a `Command`; a VLM wrapper can subclass
`CommandProvider` and return its parsed answer.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod

from hybridplan.scene import Command, Scene


class CommandProvider(ABC):
    @abstractmethod
    def command(self, scene: Scene) -> Command:
        """The command for this (observed) scene."""


class SceneCommandProvider(CommandProvider):
    """The command the data loader derived from the route (`Scene.command`)."""

    def command(self, scene: Scene) -> Command:
        return scene.command


TEXT_RULES: tuple[tuple[str, Command], ...] = (
    (r"\b(turn|go|bear|keep|merge|change lanes?)\s+(to\s+the\s+)?left\b|^left$", Command.LEFT),
    (r"\b(turn|go|bear|keep|merge|change lanes?)\s+(to\s+the\s+)?right\b|^right$", Command.RIGHT),
    (r"\b(go\s+straight|straight|keep\s+(the\s+)?lane|follow\s+(the\s+)?(lane|road)|continue|go\s+ahead)\b",
     Command.STRAIGHT),
    (r"\b(stop|halt|pull\s+over|wait|yield)\b", Command.UNKNOWN),
)
"""Instruction patterns, tried in order (case-insensitive). "stop" and its kin map to UNKNOWN:
the 4-way command has no stop, and UNKNOWN (no route intent) leaves the decision to slow down
to the scene context and the downstream scorer instead of forcing a direction."""


def command_from_text(text: str) -> Command:
    """Map an instruction ("turn left", "keep lane", "go straight", "turn right", "stop") to a Command.

    Text matching no rule gives UNKNOWN.
    """
    t = " ".join(text.lower().split())
    for pattern, cmd in TEXT_RULES:
        if re.search(pattern, t):
            return cmd
    return Command.UNKNOWN


class TextCommandProvider(CommandProvider):
    """A fixed text instruction (e.g. from a user or a language model), mapped by `command_from_text`."""

    def __init__(self, text: str):
        self.text = text
        self._command = command_from_text(text)

    def command(self, scene: Scene) -> Command:
        return self._command
