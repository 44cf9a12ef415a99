"""The ``splatr`` command line. Each command lives in its own module, imported only when run.

Only this package turns :class:`splatr_data.errors.SplatrError` into a one-line message and an
exit code; library code raises. ``splatr --help`` imports no torch, MuJoCo or ai2thor.
"""

from __future__ import annotations

import importlib
import logging
import sys

import click

from splatr_data import __version__
from splatr_data.errors import SplatrError

# command name -> "module:attribute"; modules load lazily so --help stays fast and light.
COMMANDS: dict[str, str] = {
    "record": "splatr_pipeline.cli.record:record",
    "process": "splatr_pipeline.cli.process:process",
    "execute": "splatr_pipeline.cli.execute:execute",
    "eval": "splatr_pipeline.cli.evaluate:eval_command",
    "demo": "splatr_pipeline.cli.demo:demo",
    "dataset": "splatr_pipeline.cli.dataset:dataset",
    "worlds": "splatr_pipeline.cli.worlds:worlds",
}

HELP = {
    "record": "Record walkthrough and unshuffle exploration of episodes into a dataset.",
    "process": "Run the cached offline stages (point cloud, splat, renders, perception, matches).",
    "execute": "Replay matches in the world and score episodes with the RoomR metrics.",
    "eval": "Record, process and execute a set of episodes; print the paper's table.",
    "demo": "One embedded episode end to end, with an HTML report.",
    "dataset": "Inspect, verify and share datasets.",
    "worlds": "List worlds, whether they run here, and their rooms.",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                return _not_yet(cmd_name)
            raise
        return getattr(module, attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, HELP.get(name, "")) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _not_yet(name: str) -> click.Command:
    @click.command(name=name, help=HELP.get(name, ""))
    def cmd() -> None:
        raise click.ClickException(f"`splatr {name}` is not available in this build")

    return cmd


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="splatr")
@click.option("-v", "--verbose", count=True, help="More log output (-vv for debug).")
def cli(verbose: int) -> None:
    """splatr: visual room rearrangement with Gaussian splats, as a dataset-centric tool."""
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


def main(argv: list[str] | None = None) -> int:
    """Console entry point: expected errors print one line and exit 2 (no traceback)."""
    try:
        rv = cli.main(args=argv, prog_name="splatr", standalone_mode=False)
    except SplatrError as exc:
        click.echo(f"error: {exc}", err=True)
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except click.ClickException as exc:
        exc.show()
        return 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":
    sys.exit(main())
