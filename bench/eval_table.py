"""The paper's table over episodes spread across several datasets (e.g. evals run in parallel).

    python bench/eval_table.py --budget official DATASET:IDS [DATASET:IDS ...]

IDS is a selector for the dataset's episodes (``tiny__dev__0-9``, comma lists). Prints the table
as JSON and Markdown; each dataset's own per-episode results are read as `splatr eval` wrote them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from splatr_data.dataset import Dataset
from splatr_pipeline.evaluate import build_table
from splatr_pipeline.execute.results import read_result
from splatr_pipeline.metrics import EpisodeMetrics, aggregate


def expand(ids: str) -> list[str]:
    out = []
    for tok in ids.split(","):
        head, _, rng = tok.rpartition("__")
        if "-" in rng:
            a, b = rng.split("-")
            out += [f"{head}__{i}" for i in range(int(a), int(b) + 1)]
        else:
            out.append(tok)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--budget", default="official")
    ap.add_argument("--profile", default="geometric")
    ap.add_argument("parts", nargs="+", metavar="DATASET:IDS")
    args = ap.parse_args()
    metrics, failures, counts, episodes = [], Counter(), Counter(), []
    for part in args.parts:
        root, ids = part.split(":", 1)
        ds = Dataset.open(root)
        present = [e for e in expand(ids) if (ds.episode(e).results_dir / "result.json").is_file()]
        if not present:
            continue
        t = build_table(ds, present, world="mujoco", profile=args.profile, budget_name=args.budget)
        failures.update(t.failures)
        counts.update({k: v for k, v in t.counts.items() if not k.startswith("mean")})
        for eid in present:
            metrics.append(
                EpisodeMetrics.from_dict(read_result(ds.episode(eid).results_dir).metrics)
            )
        episodes += t.episodes
    row = aggregate(metrics).table_row()
    agg = aggregate(metrics)
    out = {
        "budget": args.budget,
        "profile": args.profile,
        "episodes": len(metrics),
        "fixed_strict_pct": row["fixed_strict_pct"],
        "success_pct": row["success_pct"],
        "misplaced": agg.prop_misplaced,
        "energy_remaining": agg.energy_prop,
        "fixed_pct": row["fixed_pct"],
        "counts": dict(counts),
        "failures": dict(failures),
        "per_episode": episodes,
    }
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
