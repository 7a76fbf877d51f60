"""The `swarm` app: its error handling and the helpers every command module shares. User errors
become one line on stderr and exit code 1."""

from __future__ import annotations

import functools
import sys
from typing import Annotated

import typer
from rich.console import Console

from swarm.core.errors import ExitCode, SwarmError

app = typer.Typer(add_completion=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="A Zenoh-distributed, multi-process UAV swarm runtime.")
err = Console(stderr=True)


def help_without_command(ctx: typer.Context) -> None:
    """`swarm` or `swarm bench` alone: the help, exit 0."""
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


def _version(value: bool) -> None:
    if value:
        from swarm.core.provenance import provenance

        p = provenance()
        typer.echo(f"swarm {p['version'] or 'unknown'}" + (f" (commit {p['commit'][:12]})" if p["commit"] else ""))
        raise typer.Exit(0)


@app.callback(invoke_without_command=True)
def _root(ctx: typer.Context, version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="print the version (and commit) and exit")] = False) -> None:
    help_without_command(ctx)


def user_errors(fn):
    """Turn the project's errors into one line naming the problem and the fix."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SwarmError as exc:
            err.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper


def watch_parent(enabled: bool) -> None:
    if enabled:
        from swarm.core.lifecycle import exit_when_orphaned

        exit_when_orphaned()


# (command, old flag): its name now, the one every command uses for that meaning
RENAMED = {("observe", "--save"): "--record", ("up", "--observe-serve"): "--serve", ("up", "--observe"): "--spawn",
           ("observe", "--until-done"): "--exit-with-run", ("world", "--start-timeout"): "--join-timeout"}


def main(argv: list[str] | None = None) -> None:
    """The console script: a usage error (unknown flag, bad value) is one line and exit 1, like
    every other user error (click's own exit 2 would read as "ran without success")."""
    try:
        code = app(args=argv, prog_name="swarm", standalone_mode=False)
    except typer.Abort:  # end of input at a prompt
        sys.exit(ExitCode.INTERRUPTED)
    except typer.TyperException as exc:  # typer's click errors: usage, bad parameter
        ctx = getattr(exc, "ctx", None)
        hint = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
        message = exc.format_message()
        renamed = RENAMED.get((getattr(ctx, "info_name", None), getattr(exc, "option_name", None)))
        if renamed is not None:
            message = f"{exc.option_name} is called {renamed} now"
        elif getattr(exc, "option_name", None) == "--json":
            message += " (--json PATH writes to PATH; --json - to standard output)"
        err.print(f"[bold red]error:[/] {message}{hint}", highlight=False, soft_wrap=True)
        sys.exit(ExitCode.USER_ERROR)
    sys.exit(code if isinstance(code, int) else 0)
