"""``splatr dataset``: info, verify, recover, push, pull."""

from __future__ import annotations

import json
from pathlib import Path

import click

from splatr_data.errors import IntegrityError


def _human(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} GB"


@click.group()
def dataset() -> None:
    """Inspect, verify and share datasets."""


@dataset.command()
@click.argument("path", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(path: Path, as_json: bool) -> None:
    """Episodes, stages, frames, sizes and cached stages of the dataset at PATH."""
    from splatr_data.dataset import Dataset
    from splatr_data.verify import dataset_info

    summary = dataset_info(Dataset.open(path))
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(
        f"[bold]{summary['root']}[/] format {summary['format_version']}, "
        f"{len(summary['episodes'])} episodes, {summary['artifacts']} artifacts, "
        f"recordings {_human(summary['recording_bytes'])}"
    )
    table = Table(
        "episode", "world", "room", "split", "recordings (frames)", "cached stages", "result"
    )
    for ep in summary["episodes"]:
        recs = ", ".join(
            f"{k} {v.get('frames', '?')}{'' if v.get('complete', True) else ' (incomplete)'}"
            f" {_human(v['bytes'])}"
            if "bytes" in v
            else f"{k} error"
            for k, v in ep["recordings"].items()
        )
        table.add_row(
            ep["episode_id"],
            ep["world"],
            ep["room"],
            ep["split"],
            recs or "-",
            ", ".join(ep["stages"]) or "-",
            "yes" if ep["has_results"] else "-",
        )
    console.print(table)


@dataset.command()
@click.argument("path", type=click.Path(path_type=Path))
def verify(path: Path) -> None:
    """Check every artifact's hashes and schemas; exit non-zero on any mismatch."""
    from splatr_data.dataset import Dataset
    from splatr_data.verify import verify_dataset

    report = verify_dataset(Dataset.open(path))
    for line in report.problems:
        click.echo(f"FAIL {line}", err=True)
    if not report.ok:
        raise IntegrityError(
            f"{len(report.problems)} problem(s) in {report.checked_artifacts} artifacts", path
        )
    click.echo(f"ok: {report.checked_artifacts} artifacts, {report.checked_files} files verified")


@dataset.command()
@click.argument("path", type=click.Path(path_type=Path))
def recover(path: Path) -> None:
    """Finalize recordings whose writer died, keeping every flushed frame."""
    from splatr_data.dataset import Dataset
    from splatr_data.recording import read_recording_meta, recover_recording
    from splatr_data.types import STAGES

    ds = Dataset.open(path)
    n_rec = 0
    for eid in ds.episode_ids():
        ep = ds.episode(eid)
        for stage in (*STAGES, "execute"):
            rdir = ep.recording_dir(stage)
            if not (rdir / "recording.json").is_file():
                continue
            if read_recording_meta(rdir, allow_incomplete=True).get("complete"):
                continue
            n = recover_recording(rdir)
            ep.register_recording(stage)
            click.echo(f"recovered {eid}/{stage}: {n} frames")
            n_rec += 1
    click.echo(f"{n_rec} recording(s) recovered")


@dataset.command()
@click.argument("path", type=click.Path(path_type=Path))
@click.argument("url")
@click.option("--overwrite", is_flag=True, help="Replace a dataset at URL.")
def push(path: Path, url: str, overwrite: bool) -> None:
    """Copy the dataset at PATH to URL (any fsspec target)."""
    from splatr_data.share import push as push_dataset

    n = push_dataset(path, url, overwrite=overwrite)
    click.echo(f"pushed {n} files to {url}")


@dataset.command()
@click.argument("url")
@click.argument("path", type=click.Path(path_type=Path))
@click.option("--overwrite", is_flag=True, help="Write into a non-empty PATH.")
def pull(url: str, path: Path, overwrite: bool) -> None:
    """Copy a dataset from URL into PATH, then verify it."""
    from splatr_data.dataset import Dataset
    from splatr_data.share import pull as pull_dataset
    from splatr_data.verify import verify_dataset

    n = pull_dataset(url, path, overwrite=overwrite)
    report = verify_dataset(Dataset.open(path))
    if not report.ok:
        raise IntegrityError(f"pulled {n} files but {len(report.problems)} problem(s)", path)
    click.echo(f"pulled {n} files into {path}; verified")
