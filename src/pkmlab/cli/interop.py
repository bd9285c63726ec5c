"""`pkmlab export` (a robot as MJCF, or as a spanning-tree URDF with its loop closures) and `pkmlab validate`
(pkmlab's dynamics against MuJoCo's exact constrained solve). Issue 20; docs/mujoco.md."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from ..errors import ConfigError, PkmlabError
from ..exits import fail as _fail, out
from .common import _check_out_file, _write_json_file, _write_text_file

interop_app = typer.Typer()
"""`pkmlab export`, `pkmlab validate`."""

FORMATS = ("mjcf", "urdf")


def _robot(source: str, payload_kg: float | None):
    """(robot, torque limit [N m], the elastic setting, notes, whether the scenario's plant is elastic) of a
    preset, a built-in scenario or a file (as `pkmlab robot`); a scenario's own [plant.params] when it names
    the elastic or the MuJoCo plant. ExportError for a scenario whose plant MuJoCo cannot express (a plug-in
    plant, play, a plate mount)."""
    import math

    from ..interop.mjcf import ExportError
    from ..plant.elastic_params import ElasticParams
    from .robot import DEFAULT_TORQUE_LIMITS, _robot_and_limit

    rob, limit = _robot_and_limit(source)
    elastic, notes, elastic_scenario = ElasticParams(), [], False
    from ..scenarios import Scenario, builtin_names, resolve

    sc = Scenario.builtin(source) if source in builtin_names() else (
        Scenario.from_toml(Path(source)) if Path(source).is_file() and _is_scenario(Path(source)) else None)
    if sc is not None:
        res = resolve(sc, place=False)
        if res.plant.kind not in ("rigid", "elastic", "mujoco"):
            raise ExportError(f"cannot export {source}: its plant.model {res.plant.kind!r} is not one of pkmlab's "
                              "(rigid, elastic, mujoco): MuJoCo cannot express a plant it does not know")
        for table, value in (("[plant.play]", res.play), ("[plant.structure]", res.structure)):
            if value is not None:
                raise ExportError(f"cannot export {source}: {table} has no MuJoCo element here")
        if isinstance(res.plant_params, ElasticParams):
            elastic = res.plant_params
            elastic_scenario = not elastic.is_rigid
        if res.passive_friction is not None and res.passive_friction.active:
            notes.append("[plant.passive_friction] is not in the file (no MuJoCo element has pkmlab's smooth law; "
                         "the MuJoCo plant applies it)")
    if payload_kg is not None:
        if not (math.isfinite(payload_kg) and payload_kg >= 0.0):
            raise ConfigError(f"--payload-kg: expected a finite mass >= 0 kg, got {payload_kg!r}")
        rob = rob.with_params(payload_mass=float(payload_kg))
    return rob, float(limit if limit is not None else DEFAULT_TORQUE_LIMITS.get(getattr(rob, "name", ""), 127.0)), \
        elastic, notes, elastic_scenario


def _is_scenario(path: Path) -> bool:
    import tomllib

    try:
        return "trajectory" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


@interop_app.command()
def export(
    fmt: str = typer.Argument(..., metavar="FORMAT", help="mjcf (a MuJoCo model) or urdf (the spanning tree, and "
                              "its loop closures in FILE.loops.yaml beside it)."),
    source: str = typer.Argument(..., metavar="ROBOT|FILE", help="A built-in robot (par2, r4, delta), a built-in "
                                 "scenario, or a TOML file with a [robot] table (or a whole scenario)."),
    out_path: Path = typer.Option(..., "--out", "-o", metavar="FILE", help="The file to write (must not exist)."),
    fidelity: str = typer.Option(None, "--fidelity", metavar="rods|elastic|lumped", help="What the model holds: "
                                 "rods (the Delta family's plant: thin-rod forearms), elastic (the elastic "
                                 "transmissions on it), lumped (H2; PAR2's plant). Default: a scenario's plant, else "
                                 "the robot's rigid one."),
    payload_kg: float = typer.Option(None, "--payload-kg", metavar="M", help="Payload on the plate [kg]."),
    force: bool = typer.Option(False, "--force", help="Replace --out (and its .loops.yaml) if it is a file."),
):
    """Write a robot as a MuJoCo model (loops closed by equality connects, motors with their torque limits
    and armature, elastic transmissions as a rotor and a twist hinge; joints motor_i as pkmlab's encoders),
    or as a URDF of its spanning tree with the loop closures beside it (for Pinocchio)."""
    from ..interop.mjcf import ExportError, mjcf

    try:
        if fmt not in FORMATS:
            raise ExportError(f"FORMAT: expected one of {', '.join(FORMATS)}, got {fmt!r}")
        rob, limit, elastic, notes, elastic_scenario = _robot(source, payload_kg)
        for n in notes:
            out.print(f"note: {escape(n)}", highlight=False)
        from ..interop.mjcf import check_fidelity, default_fidelity

        fid = check_fidelity(rob, fidelity or ("elastic" if elastic_scenario else default_fidelity(rob)))
        tr = None
        if fid == "elastic":
            if elastic.is_rigid:
                raise ExportError(f"--fidelity elastic: {source}'s transmission is rigid (use rods or lumped)")
            tr = elastic.check_against(rob)
        if fmt == "mjcf":
            _check_out_file(out_path, force)
            _write_text_file(out_path, mjcf(rob, fid, transmission=tr, torque_limit=limit), force)
            out.print(f"wrote {out_path} (MJCF, {fid})", highlight=False)
            return
        from ..interop.urdf import urdf

        loops = out_path.with_name(out_path.stem + ".loops.yaml")
        _check_out_file(out_path, force)
        _check_out_file(loops, force)
        tree, closures = urdf(rob, fid, transmission=tr, torque_limit=limit)
        _write_text_file(out_path, tree, force)
        _write_text_file(loops, closures, force)
        out.print(f"wrote {out_path} (URDF spanning tree, {fid}) and {loops} (its loop closures)", highlight=False)
    except PkmlabError as e:
        _fail(e)


@interop_app.command()
def validate(
    source: str = typer.Argument(..., metavar="ROBOT|FILE", help="A built-in robot (par2, r4, delta), a built-in "
                                 "scenario, or a TOML file with a [robot] table (or a whole scenario)."),
    states: int = typer.Option(200, "--states", metavar="N", help="Random states to compare at."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random states."),
    json_path: Path = typer.Option(None, "--json", metavar="FILE", help="Also write the report as JSON."),
    payload_kg: float = typer.Option(None, "--payload-kg", metavar="M", help="Payload on the plate [kg]."),
    force: bool = typer.Option(False, "--force", help="Replace --json if it is a file."),
):
    """Check pkmlab's dynamics against MuJoCo: accelerations of the lumped, thin-rod and elastic models
    against MuJoCo's exact constrained solve (median and worst relative error), pkmlab's inverse dynamics
    fed to MuJoCo, the loop closure and energy balance over MuJoCo's own integration, and a planted +10 %
    plate mass that must be caught. Exit 0 if every check passes, 3 otherwise, 2 on bad input."""
    from ..interop.validate import validate as run

    try:
        if states < 1:
            raise ConfigError(f"--states: expected an integer >= 1, got {states}")
        if json_path is not None:
            _check_out_file(json_path, force, "--json")
        rob = _robot(source, payload_kg)[0]
        rep = run(rob, n_states=states, seed=seed, name=getattr(rob, "name", source))
        out.print("\n".join(rep.lines()), highlight=False)
        if json_path is not None:
            _write_json_file(json_path, rep.as_dict(), force)
            out.print(f"wrote {json_path}", highlight=False)
    except PkmlabError as e:
        _fail(e)
    if not rep.passed:
        raise typer.Exit(3)
