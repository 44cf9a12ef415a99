"""Click options shared by several commands."""

from __future__ import annotations

import json
import os

import click


def _set_ai2thor_build(ctx: click.Context, param: click.Parameter, value: str | None) -> None:
    if value:
        from pathlib import Path

        from splatr_data.errors import ConfigError

        if not Path(value).exists():
            raise ConfigError(f"--ai2thor-build {value}: no such file or folder")
        os.environ["SPLATR_AI2THOR_BUILD"] = str(Path(value).resolve())


ai2thor_build_option = click.option(
    "--ai2thor-build",
    type=click.Path(),
    default=None,
    expose_value=False,
    callback=_set_ai2thor_build,
    help="A local AI2-THOR Unity build (executable or folder) for --world ai2thor; "
    "same as $SPLATR_AI2THOR_BUILD.",
)


profile_option = click.option(
    "--profile",
    default="auto",
    show_default=True,
    type=click.Choice(["auto", "geometric", "foundation"]),
    help="Perception profile (auto: foundation where its weights are present, else geometric).",
)

budget_option = click.option(
    "--budget",
    "budget_name",
    default="official",
    show_default=True,
    type=click.Choice(["official", "splatr"]),
    help="Step budgets: official 250/500, splatr 1000/1500.",
)

device_option = click.option(
    "--device", default="auto", show_default=True, type=click.Choice(["auto", "cpu", "cuda"])
)

set_option = click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="STAGE.FIELD=VALUE",
    help="Override a stage setting (as in `splatr process`); execute.FIELD sets the executor.",
)


def parse_set(values: tuple[str, ...]) -> dict[str, dict[str, object]]:
    """``--set splat.steps=500`` -> {"splat": {"steps": 500}} (values parsed as JSON if they can be)."""
    from splatr_data.errors import ConfigError

    out: dict[str, dict[str, object]] = {}
    for item in values:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set {item!r}: expected STAGE.FIELD=VALUE")
        lhs, raw = item.split("=", 1)
        stage, name = lhs.split(".", 1)
        try:
            value: object = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out.setdefault(stage, {})[name] = value
    return out
