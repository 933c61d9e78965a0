"""The top-level CLI: every command offered, a command's run imports only its own module, and
the version the installed distribution reports (pyproject.toml reads ``__version__``)."""

import json
import subprocess
import sys
from importlib.metadata import version

import antx_offboard
from antx_offboard.cli import COMMANDS

#: what ``antx-offboard --help`` offers: each module of COMMANDS, serve's two service helpers
OFFERED = ("fly", "serve", "status", "select", "emulate", "experiments", "log", "identify", "analyze")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "antx_offboard", *args], capture_output=True,
                          text=True, timeout=60)


def _listed(help_text: str) -> list[str]:
    return [line.split()[0] for line in help_text.splitlines() if line.startswith("    ") and line[4] != " "]


def test_help_and_a_wrong_command_list_every_command():
    out = _cli("--help").stdout
    assert _listed(out) == list(OFFERED), out
    # the top level's help asked for before a command word is the whole list too
    assert _listed(_cli("-h", "fly").stdout) == list(OFFERED)
    p = _cli("flyy")
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert all(f"'{name}'" in p.stderr for name in OFFERED), p.stderr


def test_a_command_imports_only_its_own_module():
    # GIVEN `emulate --help` run through the console script's main in a fresh interpreter
    code = ("import sys, json\nfrom antx_offboard.cli import main\ntry:\n    main(['emulate', '--help'])\n"
            "except SystemExit:\n    pass\nprint(json.dumps(sorted(m for m in sys.modules if m.startswith"
            "(('antx_offboard.commands.', 'importlib.metadata')))))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    loaded = json.loads(p.stdout.splitlines()[-1])
    # THEN the other commands' modules (analyze: numpy, python-control) were never imported,
    # nor importlib.metadata (the version is a literal)
    assert loaded == ["antx_offboard.commands.emulate"]
    assert set(COMMANDS) - {"emulate"} == {"fly", "serve", "experiments", "log", "identify", "analyze"}


def test_every_command_still_runs_its_own_help():
    for name in OFFERED:
        p = _cli(name, "--help")
        assert p.returncode == 0 and p.stdout.startswith(f"usage: antx-offboard {name}"), (name, p.stderr)


def test_version_is_the_installed_distributions():
    p = _cli("--version")
    assert p.returncode == 0
    assert p.stdout.strip() == f"antx-offboard {version('antx-offboard')}" == f"antx-offboard {antx_offboard.__version__}"
