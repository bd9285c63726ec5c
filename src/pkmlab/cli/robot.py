"""`pkmlab robot`: a robot's design summary over a region of its workspace (reach, conditioning, torques at rest)."""

from __future__ import annotations

from pathlib import Path

import typer

from ..errors import ConfigError, PkmlabError
from ..exits import fail as _fail, out
from .common import _floats_n, _read_toml

robot_app = typer.Typer()
"""`pkmlab robot`."""


def _robot_and_limit(source: str):
    """(robot model, motor torque limit or None) of a preset name, a built-in scenario, a scenario file
    or a robot file (a TOML file with a [robot] table as in a scenario)."""
    from ..scenarios import Scenario, builtin_names, registry as R
    from ..scenarios.schema import RobotSpec, _from_pydantic, resolve_robot

    if source in R.ROBOT_PRESETS:
        fam, name, params = resolve_robot(RobotSpec(preset=source), source)
        return R.ROBOT_FAMILIES[fam].make(params, name), DEFAULT_TORQUE_LIMITS.get(source)
    if source in builtin_names():
        from ..scenarios import resolve

        res = resolve(Scenario.builtin(source))
        return res.robot, res.actuator.torque_limit
    path = Path(source)
    if not path.is_file():
        raise ConfigError(f"{source}: not a robot ({', '.join(R.ROBOT_PRESETS)}), a built-in scenario "
                          f"({', '.join(builtin_names())}) or a file")
    data = _read_toml(path, str(path))
    if "trajectory" in data:
        from ..scenarios import resolve

        res = resolve(Scenario.from_toml(path), place=False)  # the robot only: no "auto" gains placed
        return res.robot, res.actuator.torque_limit
    if "robot" not in data or not isinstance(data["robot"], dict):
        raise ConfigError(f"{path}: expected a [robot] table (preset, or family with params), as in a scenario")
    from pydantic import ValidationError

    try:
        spec = RobotSpec.model_validate(data["robot"])
    except ValidationError as e:
        raise _from_pydantic(e, str(path)) from None
    from ..scenarios.tables import ScenarioError

    try:
        fam, name, params = resolve_robot(spec, path.stem)
    except ScenarioError as e:
        raise e.located(str(path)) from None
    limit = data.get("torque_limit_nm", DEFAULT_TORQUE_LIMITS.get(spec.preset or ""))
    return R.ROBOT_FAMILIES[fam].make(params, name), limit


@robot_app.command()
def robot(
    source: str = typer.Argument(..., metavar="ROBOT|SCENARIO|FILE", help="A built-in robot (par2, r4, delta), a built-in scenario, or a TOML file with a [robot] table (or a whole scenario)."),
    acceleration_g: float = typer.Option(20.0, "--acceleration-g", metavar="G", help="Peak Cartesian acceleration the torque check is for [G], in the worst direction at each point."),
    torque_limit: float = typer.Option(None, "--torque-limit", metavar="NM", help="Motor torque limit [N.m] (default: the scenario's, or the built-in robot's)."),
    radius: float = typer.Option(None, "--radius", metavar="M", help="Delta family: the region's cylinder radius [m]."),
    z_range: str = typer.Option(None, "--z-range", metavar="ZMIN,ZMAX", help="The region's height range [m] (Delta family: the cylinder; five-bar: the rectangle)."),
    centre: str = typer.Option(None, "--centre", metavar="X,Y", help="Delta family: the cylinder's axis [m] (default 0,0)."),
    x_range: str = typer.Option(None, "--x-range", metavar="XMIN,XMAX", help="Five-bar: the region's x range [m]."),
    figure: Path = typer.Option(None, "--figure", metavar="FILE", help="Write the conditioning map there (.png, .pdf or .svg)."),
    json_path: Path = typer.Option(None, "--json", metavar="FILE", help="Also write the summary as JSON."),
):
    """Design summary of a robot over a region of its workspace: workspace check, worst conditioning,
    the peak motor torque an acceleration needs, joint swing, Cartesian mass; and a conditioning map.
    Without a region option, the robot's default region (the paper's for R4, PAR2's cycle, ...)."""
    import json as _json

    from ..robots import design as DS

    try:
        rob, limit = _robot_and_limit(source)
        limit = torque_limit if torque_limit is not None else limit
        zr = _floats_n("--z-range", z_range, 2)
        region = None
        if any(v is not None for v in (radius, zr, centre, x_range)):
            base = DS.default_region(rob)
            if isinstance(base, DS.Cylinder):
                if x_range is not None:
                    raise ConfigError("--x-range is for five-bar robots; a Delta-family region is --radius, --z-range, --centre")
                z0, z1 = zr if zr is not None else (base.centre[2] - base.height / 2, base.centre[2] + base.height / 2)
                region = DS.Cylinder.from_z_range(radius if radius is not None else base.radius, z0, z1,
                                                  _floats_n("--centre", centre, 2) or (base.centre[0], base.centre[1]),
                                                  name="given")
            else:
                if radius is not None or centre is not None:
                    raise ConfigError("--radius and --centre are for the Delta family; a five-bar region is --x-range, --z-range")
                region = DS.Rectangle(_floats_n("--x-range", x_range, 2) or base.x_range, zr or base.z_range, name="given")
        summary = DS.design_summary(rob, region, acceleration_g, torque_limit=limit)
        out.print(DS.format_summary(summary), highlight=False)
        if figure is not None:
            path = DS.conditioning_map_figure(rob, region or DS.default_region(rob), figure)
            out.print(f"wrote {path}", highlight=False)
        if json_path is not None:
            json_path.write_text(_json.dumps(summary, indent=2) + "\n")
            out.print(f"wrote {json_path}", highlight=False)
    except PkmlabError as e:
        _fail(e)
    except OSError as e:
        _fail(ConfigError(f"cannot write the output: {e}"))


DEFAULT_TORQUE_LIMITS = {"par2": 500.0, "r4": 127.0, "delta": 150.0}
