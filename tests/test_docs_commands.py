"""Every command the README and the docs show exists: its tool, its sub-command and each of
its ``--flags`` are in the tool's ``--help``; a training command's ``key=value`` overrides
resolve (``--print-config``, nothing runs); console scripts are the package's."""

import contextlib
import importlib
import io
import re
import runpy
import shlex
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", ROOT / "experiments" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMAND = re.compile(r"(?:python3? -m dhal_jax[\w.]*|python experiments/\w+\.py|dhal-[a-z0-9]+)(?=[\s`]|$)[^`|\n]*")
#: Placeholders a reader fills in: such a command is checked for its tool and flags only.
PLACEHOLDER = re.compile(r"[\[<]|\.\.\.|\bRUN\b|\bNAME\b|\bKEY\b|=K\b|paperN|FILES_AT|\bPNG\b|\bT4\b")
SUBCOMMANDS = {"dhal_jax.bench": ("env", "train", "cost", "learner", "profile", "seeds")}


def documented_commands():
    found = {}
    for page in PAGES:
        for match in COMMAND.finditer(page.read_text()):
            text = match.group(0).split("  #")[0].split(" # ")[0].strip().rstrip("\\").strip()
            found.setdefault(text, page.relative_to(ROOT).as_posix())
    return sorted(found.items())


COMMANDS = documented_commands()


def tool_of(words):
    """(module or script, the rest of the words) of a command."""
    if words[0].startswith("dhal-"):
        return f"dhal_jax.{words[0][5:]}", words[1:]
    if words[1] == "-m":
        return words[2], words[3:]
    return words[1], words[2:]


def help_text(tool, args=()) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        if tool.endswith(".py"):
            saved = sys.argv
            sys.argv = [tool, *args, "--help"]
            try:
                runpy.run_path(str(ROOT / tool), run_name="__main__")
            finally:
                sys.argv = saved
        else:
            importlib.import_module(tool).main([*args, "--help"])
    return out.getvalue()


def test_the_docs_show_commands():
    assert len(COMMANDS) > 30
    assert any(c.startswith("python experiments/recipe.py") for c, _ in COMMANDS)


def test_console_scripts_in_the_docs_are_the_packages():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    for command, page in COMMANDS:
        word = command.split()[0]
        if word.startswith("dhal-"):
            assert word in scripts, f"{page}: {word} is not a console script"


@pytest.mark.parametrize("command, page", COMMANDS, ids=[c[:70] for c, _ in COMMANDS])
def test_documented_command_exists(command, page):
    words = shlex.split(command.replace("<", "").replace(">", ""))
    tool, rest = tool_of(words)
    if tool == "dhal_jax.<tool>" or tool == "dhal_jax.":
        return
    sub = [rest[0]] if tool in SUBCOMMANDS and rest and rest[0] in SUBCOMMANDS[tool] else []
    text = help_text(tool, sub)
    assert "usage" in text.lower(), f"{page}: `{command}`: no --help from {tool}"
    for word in rest:
        flag = word.split("=")[0]
        if flag.startswith("--"):
            assert re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", text), f"{page}: `{command}`: {tool} has no {flag}"
    if tool == "dhal_jax.train" and not PLACEHOLDER.search(command) and "--resume" not in rest:
        keep = [w for w in rest if w not in ("--print-config",)]
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert importlib.import_module(tool).main([*keep, "--print-config"]) == 0, f"{page}: `{command}`"
