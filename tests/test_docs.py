"""The docs show only commands the CLI accepts.

Every `swarm ...` command line in the shell code blocks of README.md and docs/*.md (```bash,
```sh, ```shell, ```console, and the lines of bare ``` blocks that start with `swarm ` or
`$ swarm `) must name an existing subcommand path (`swarm bench mc`) and only flags that
subcommand accepts. The truth is the click command tree typer builds from the app, so no
process is started and nothing is kept in step by hand.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
SHELL_LANGS = {"bash", "sh", "shell", "console"}
SEPARATORS = {"|", "||", "&&", ";", "&", "(", ")", "|&", ";;"}  # shlex punctuation that ends a command
PREFIXES = {"$", "do", "then", "else", "time", "exec", "command", "env", "sudo"}  # before the command word
ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
FENCE = re.compile(r"^\s*(```+|~~~+)\s*([^\s`]*)")


@dataclass(frozen=True)
class Shown:
    """One `swarm ...` command as a doc shows it."""

    file: str
    line: int  # 1-based, where the (possibly continued) line starts
    text: str  # the logical line, continuations joined
    argv: tuple[str, ...]  # the words after `swarm`


def shell_lines(markdown: str) -> list[tuple[int, str]]:
    """(line number, logical line) of every command line of the shell blocks (`_is_command_line`),
    continuations joined."""
    out: list[tuple[int, str]] = []
    fence: str | None = None
    lang = ""
    pending: tuple[int, str] | None = None  # a line ending in a backslash, waiting for the rest
    for number, raw in enumerate(markdown.splitlines(), start=1):
        m = FENCE.match(raw)
        if fence is None:
            if m:
                fence, lang = m.group(1), m.group(2).lower()
            continue
        if m and m.group(1).startswith(fence) and not m.group(2):
            fence, pending = None, None
            continue
        if pending is None and not _is_command_line(lang, raw):
            continue
        start, text = pending if pending else (number, "")
        text = f"{text} {raw.strip()}" if text else raw.strip()
        if text.endswith("\\"):
            pending = (start, text[:-1].rstrip())
            continue
        pending = None
        out.append((start, text))
    return out


def _is_command_line(lang: str, line: str) -> bool:
    """Whether a block's line is a command: every line of a shell block, the prompted (`$ `)
    lines of a console block (the rest is output), the `swarm` lines of a bare block."""
    s = line.lstrip()
    if lang == "console":
        return s.startswith("$ ")
    if lang in SHELL_LANGS:
        return True
    return lang == "" and (s.startswith("swarm ") or s.startswith("$ swarm "))


def _words(line: str) -> list[str]:
    lex = shlex.shlex(line, posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    lex.commenters = "#"
    try:
        return list(lex)
    except ValueError:  # an unbalanced quote: fall back to plain words
        return line.split("#", 1)[0].split()


def commands_in(line: str) -> list[list[str]]:
    """The argv after `swarm` (or `python -m swarm`) of every swarm command on a shell line:
    split at pipes, `&&`, `;` and parentheses, past env assignments and a `$ ` prompt."""
    segments: list[list[str]] = [[]]
    for word in _words(line):
        if word in SEPARATORS:
            segments.append([])
        else:
            segments[-1].append(word)
    found = []
    for seg in segments:
        k = 0
        while k < len(seg) and (seg[k] in PREFIXES or ASSIGNMENT.match(seg[k])):
            k += 1
        if seg[k:k + 1] == ["swarm"]:
            found.append(seg[k + 1:])
        elif seg[k:k + 1] in (["python"], ["python3"]) and seg[k + 1:k + 3] == ["-m", "swarm"]:
            found.append(seg[k + 3:])
    return found


def shown_commands(path: Path) -> list[Shown]:
    name = str(path.relative_to(ROOT))
    return [Shown(name, number, text, tuple(argv))
            for number, text in shell_lines(path.read_text())
            for argv in commands_in(text)]


# --- the CLI's truth ------------------------------------------------------------------------

def cli():
    """The command tree typer builds from the `swarm` app (imported only when a test needs it)."""
    import typer

    from swarm.cli import app

    return typer.main.get_command(app)


def _subcommands(command) -> dict[str, object] | None:
    """A group's subcommands by name; None for a leaf command. (Duck-typed: typer builds its
    tree from click's classes or, in newer releases, from its own copy of them.)"""
    subs = getattr(command, "commands", None)
    return dict(subs) if isinstance(subs, dict) else None


def _options(command) -> dict[str, object]:
    """Every spelling of every option of a command (`--auth`, `--no-auth`, `--help`)."""
    opts: dict[str, object] = {"--help": None}
    for param in command.params:
        if getattr(param, "param_type_name", "") == "option":
            for spelling in (*param.opts, *param.secondary_opts):
                opts[spelling] = param
    return opts


def _takes_value(param) -> bool:
    return param is not None and not getattr(param, "is_flag", False) and not getattr(param, "count", False)


def problems(shown: Shown, root) -> list[str]:
    """What is wrong with one shown command: an unknown subcommand or unknown flags."""
    command, path = root, ["swarm"]
    words = list(shown.argv)
    k = 0
    while (subs := _subcommands(command)) is not None and k < len(words) and not words[k].startswith("-"):
        if words[k] not in subs:
            return [f"{' '.join(path)} has no subcommand {words[k]!r} (choose {', '.join(subs)})"]
        command = subs[words[k]]
        path.append(words[k])
        k += 1
    opts = _options(command)
    bad = []
    while k < len(words):
        word = words[k]
        k += 1
        if not word.startswith("-") or word == "-" or re.fullmatch(r"-\d[\d.]*", word):
            continue
        name, has_value = word.split("=", 1)[0], "=" in word
        if name not in opts:
            bad.append(f"{' '.join(path)} does not accept {name}")
        elif _takes_value(opts[name]) and not has_value:
            k += 1  # its value, whatever it looks like
    return bad


def report(commands: list[Shown], root) -> list[str]:
    return [f"{c.file}:{c.line}: {problem}\n    {c.text}" for c in commands for problem in problems(c, root)]


# --- the tests ------------------------------------------------------------------------------

def test_every_swarm_command_in_the_docs_exists_with_the_flags_shown():
    commands = [c for path in DOC_FILES for c in shown_commands(path)]
    assert len(commands) > 50, f"the extractor found only {len(commands)} swarm commands in the docs"
    bad = report(commands, cli())
    assert not bad, "commands in the docs that the CLI refuses:\n" + "\n".join(bad)


def test_the_extractor_reads_continuations_prompts_env_prefixes_pipes_and_bare_blocks():
    doc = "\n".join([
        "text `swarm up --not-in-a-block`",
        "```bash",
        "swarm up --n 5 \\",
        "    --planner tapf   # a comment --not-a-flag",
        "$ swarm ps --json - | head && FOO=1 BAR=2 swarm kill uav-1 --signal STOP",
        "for r in 0:5; do swarm bench mc --seed $r; done",
        "python -m swarm observe --record x.rrd",
        "```",
        "```",
        "host A: swarm up --ignored",
        "$ swarm world --run R",
        "```",
        "```python",
        "swarm up --not-shell",
        "```",
        "```console",
        "$ swarm ps --run R",
        "swarm up: error: output, not a command --x",
        "```",
    ])
    lines = shell_lines(doc)
    assert [n for n, _ in lines] == [3, 5, 6, 7, 11, 17]
    argvs = [argv for _, text in lines for argv in commands_in(text)]
    assert argvs == [
        ["up", "--n", "5", "--planner", "tapf"],
        ["ps", "--json", "-"],
        ["kill", "uav-1", "--signal", "STOP"],
        ["bench", "mc", "--seed", "$r"],
        ["observe", "--record", "x.rrd"],
        ["world", "--run", "R"],
        ["ps", "--run", "R"],
    ]


@pytest.mark.parametrize(("argv", "complaint"), [
    (("up", "--n", "5", "--no-such-flag"), "swarm up does not accept --no-such-flag"),
    (("bench", "nope", "--json", "x"), "swarm bench has no subcommand 'nope'"),
    (("bench", "mc", "--seed=0:3", "--planners", "oapf"), "swarm bench mc does not accept --planners"),
])
def test_a_wrong_command_is_reported_with_what_is_wrong(argv, complaint):
    found = problems(Shown("x.md", 1, "", argv), cli())
    assert [p.split(" (choose")[0] for p in found] == [complaint]


def test_accepted_forms_pass():
    root = cli()
    for argv in (("up", "--no-auth", "--set=k_rep=300", "--chaos", "--not-a-flag-but-a-value"),
                 ("bench", "mc-report", "a.json", "b.json", "--markdown", "t.md"),
                 ("kill", "uav-2", "--signal", "STOP"), ("--help",), ("bench", "--help")):
        assert problems(Shown("x.md", 1, "", argv), root) == [], argv
