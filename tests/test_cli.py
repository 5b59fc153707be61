"""The command line dispatches to per-command modules and fails plainly on unknown input."""

import subprocess
import sys

from services import cli


def test_every_command_names_a_module_and_help():
    assert set(cli.COMMANDS) >= {
        "demo", "up", "down", "status", "experiment", "bench", "topic", "scenario", "viewer"
    }
    for module_name, help_text in cli.COMMANDS.values():
        assert module_name.startswith(("services.commands.", "deploy.launcher.")) and help_text


def test_unknown_command_exits_2_with_usage():
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "no-such-command"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr
