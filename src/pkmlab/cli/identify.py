"""`pkmlab identify`: a robot's own parameters from its own logs (issue 19).

- ``dynamics`` (``identify_dynamics``): the closed-chain IDIM on a run folder or a real robot's log;
- ``design`` and ``modes`` (``identify_design``): exciting trajectories and modal identification.

The numerics live in ``pkmlab.identification``; these modules parse, show progress and write.
"""

from __future__ import annotations

import typer

identify_app = typer.Typer(no_args_is_help=True)
"""`pkmlab identify`."""
