"""Execution: the online stage that replays matches in a world and scores the episode.

- :mod:`.geometry` — pure projection / pixel / heading helpers;
- :mod:`.agent` — :class:`Rearranger`, the careful pick/place/open agent on a Navigator;
- :mod:`.run` — :func:`execute_episode` (reset, replay, score, write) and :func:`execute_matches`;
- :mod:`.results` — :class:`EpisodeResult`, the result JSON and Parquet row (``RESULT_TABLE``);
- :mod:`.config` — :class:`ExecuteConfig`.

Execution is not a cached offline stage: it runs a live world. It reaches the world only through
:class:`recorders.protocol.World`, so MuJoCo and AI2-THOR run the same code.
"""

from splatr_pipeline.execute.config import ExecuteConfig
from splatr_pipeline.execute.results import RESULT_TABLE, EpisodeResult, read_result

__all__ = ["RESULT_TABLE", "EpisodeResult", "ExecuteConfig", "read_result"]
