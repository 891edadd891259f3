from dataclasses import replace

from hybridplan.model.command import SceneCommandProvider, TextCommandProvider, command_from_text
from hybridplan.scene import Command


def test_text_commands():
    assert command_from_text("Turn left at the next junction") == Command.LEFT
    assert command_from_text("turn right") == Command.RIGHT
    assert command_from_text("keep lane") == Command.STRAIGHT
    assert command_from_text("go straight") == Command.STRAIGHT
    assert command_from_text("change lanes to the left") == Command.LEFT
    assert command_from_text("stop") == Command.UNKNOWN
    assert command_from_text("sing a song") == Command.UNKNOWN


def test_providers(scenes):
    s = replace(scenes[0], command=Command.RIGHT)
    assert SceneCommandProvider().command(s) == Command.RIGHT
    assert TextCommandProvider("turn left").command(s) == Command.LEFT
