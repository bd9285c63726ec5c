"""How a pkmlab command ends, in one module below the command modules (``pkmlab.cli`` and
``pkmlab.realtime.cli`` both import it, neither imports the other for it): the two consoles, one
``error:`` line with exit code 2 for bad input, 130 for Ctrl-C, 143 (or the signal's code) for SIGTERM.
A command's other codes: 0 done, 3 a run that did not finish (its folder written), 1 a bug
(``cli.main``)."""

from __future__ import annotations

import contextlib

import typer
from rich.console import Console
from rich.markup import escape

from ._process import Terminated
from .errors import PkmlabError

err = Console(stderr=True, soft_wrap=True)
out = Console(soft_wrap=True)


def fail(e: Exception, code: int = 2) -> None:
    """One ``error:`` line on stderr, then exit ``code``."""
    err.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False)
    raise typer.Exit(code)


@contextlib.contextmanager
def run_errors():
    """One line for what stops a run: bad input (exit 2), Ctrl-C (130), SIGTERM (143); nothing is
    written in any of these (the run folder is staged)."""
    try:
        yield
    except PkmlabError as e:
        fail(e)
    except KeyboardInterrupt:
        err.print("interrupted: nothing was written", highlight=False)
        raise typer.Exit(130)
    except Terminated as e:
        err.print(f"{e}: nothing was written", highlight=False)
        raise typer.Exit(e.code)
