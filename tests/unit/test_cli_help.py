"""Every option of every ``formflight`` command says what it does in ``--help``."""

from __future__ import annotations

import click

from sim.cli import cli


def _options_without_help(cmd: click.Command, path: str) -> list[str]:
    if isinstance(cmd, click.Group):
        return [m for name, sub in cmd.commands.items() for m in _options_without_help(sub, f"{path} {name}")]
    return [
        f"{path} {'/'.join(p.opts)}"
        for p in cmd.params
        if isinstance(p, click.Option) and not p.hidden and not (p.help and p.help.strip())
    ]


def test_every_option_has_a_help_text() -> None:
    commands = [name for name in cli.commands]
    assert {"run", "plan", "sweep", "reproduce", "export"} <= set(commands)
    assert _options_without_help(cli, "formflight") == []
