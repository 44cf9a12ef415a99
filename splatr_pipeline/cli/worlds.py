"""``splatr worlds``: each world, whether it runs on this machine (and why not), and its rooms."""

from __future__ import annotations

import json
from typing import Any

import click


def world_report(name: str) -> dict[str, Any]:
    """What ``splatr worlds`` says about one world: runs here?, why, rooms with id patterns."""
    from recorders.registry import WORLDS

    entry = WORLDS[name]
    out: dict[str, Any] = {"world": name, "description": entry.description}
    try:
        module = entry.load()
    except ModuleNotFoundError as exc:
        if exc.name and (entry.module == exc.name or entry.module.startswith(exc.name + ".")):
            out.update(runs=False, why="not installed (backend module missing)", rooms=[])
            return out
        out.update(
            runs=False, why=f"not installed: needs the Python package {exc.name!r}", rooms=[]
        )
        return out
    probe = getattr(module, "probe", None)
    if probe is None:
        out.update(runs=False, why="backend does not provide probe()")
    else:
        try:
            ok, why = probe()
        except Exception as exc:  # a probe must not take the listing down
            ok, why = False, f"probe failed: {exc.__class__.__name__}: {exc}"
        out.update(runs=bool(ok), why=" ".join(str(why).split()))
    try:
        rooms = module.rooms() if hasattr(module, "rooms") else []
        out["rooms"] = [
            {"name": r.name, "description": r.description, "id_pattern": r.id_pattern}
            for r in rooms
        ]
    except Exception as exc:
        out["rooms"] = []
        out["rooms_error"] = f"{exc.__class__.__name__}: {exc}"
    return out


@click.command("worlds")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def worlds(as_json: bool) -> None:
    """List worlds, whether they run here (and if not, why), and their rooms."""
    from recorders.registry import WORLDS

    reports = [world_report(name) for name in WORLDS]
    if as_json:
        click.echo(json.dumps(reports, indent=2))
        return
    for r in reports:
        status = "runs here" if r["runs"] else "cannot run here"
        click.echo(f"{r['world']}: {status} - {r['why']}")
        click.echo(f"  {r['description']}")
        for room in r["rooms"]:
            click.echo(f"  - {room['name']}: {room['id_pattern']}")
            click.echo(f"      {room['description']}")
        if r.get("rooms_error"):
            click.echo(f"  (rooms unavailable: {r['rooms_error']})")
