"""The `pkmlab` command. No physics here: it parses, shows progress, and reports errors in one line.

One typer sub-app per command group, merged into the top level (``pkmlab run``, not ``pkmlab runs
run``), in the order ``pkmlab --help`` lists them:

- ``runs``: list, show, run, reproduce, check (``runner`` runs the scenarios for run and reproduce);
- ``studies``: sweep, tune, gains, calibrate;
- ``robot``: robot;
- ``bench``: bench;
- ``interop``: export, validate (MuJoCo, URDF);
- ``identify``: dynamics, design, modes (``identify_dynamics``, ``identify_design``), as the ``identify`` group;
- ``target``: the virtual target robot (``pkmlab.realtime.cli``), as the ``target`` group.

How a command ends (the ``error:`` line, exit codes 2, 130, 143) lives below them, in
``pkmlab.exits``; what the command modules share (progress bar, scenario loading, number lists,
output files) in ``common``. Adding a command: a function in the group's module, decorated with that
group's ``<group>_app.command()``.
"""

from __future__ import annotations

import os
import sys

import typer
from rich.markup import escape

from ..errors import PkmlabError
from ..exits import err, out
from . import identify_design, identify_dynamics  # noqa: F401 - their commands join identify_app
from .bench import bench_app
from .identify import identify_app
from .interop import interop_app
from .robot import robot_app
from .runs import runs_app
from .studies import studies_app

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain help: no "<bool>" placeholders after flags
    help="pkmlab: simulate and control parallel robots at very high accelerations, and reproduce "
    "Chemori, Sartori Natal & Pierrot (2013). Start with `pkmlab list`, then "
    "`pkmlab run par2-20g --out results/par2` or `pkmlab reproduce --out results`.",
)


def _version(value: bool):
    if value:
        from .. import __version__

        out.print(f"pkmlab {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print pkmlab's version and exit.")):
    pass


for _group in (runs_app, studies_app, robot_app, bench_app, interop_app):
    app.add_typer(_group)


app.add_typer(identify_app, name="identify", help="A robot's own parameters from its own logs: dynamics "
              "(closed-chain IDIM), design (exciting trajectories), modes (FRF and modal fit).")


def _mount_target() -> None:
    from ..realtime.cli import target_app

    app.add_typer(target_app, name="target", help="The virtual target robot over UDP: serve a simulated robot, "
                  "run a scenario's controllers against it in real time.")


_mount_target()


def main() -> None:
    try:
        app()
    except PkmlabError as e:  # errors raised outside a command body
        err.print(f"error: {escape(str(e))}", highlight=False)
        sys.exit(2)
    except Exception as e:  # a bug: one line, the traceback only on request
        if os.environ.get("PKMLAB_DEBUG"):
            raise
        err.print(f"error: internal error, a bug in pkmlab: {type(e).__name__}: {escape(str(e))} "
                  "(set PKMLAB_DEBUG=1 to see the traceback, and please report it)", highlight=False)
        sys.exit(1)
