"""``--set OWNER.FIELD=VALUE`` overrides applied to a frozen config dataclass."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from splatr_data.errors import ConfigError

C = TypeVar("C")


def apply_overrides(cfg: C, overrides: dict[str, Any] | None, owner: str) -> C:
    """``cfg`` with ``overrides`` (field -> value) replaced; a list given for a tuple field
    becomes a tuple (JSON has no tuples). An unknown field is a :class:`ConfigError` naming
    ``owner`` (the stage or "execute")."""
    if not overrides:
        return cfg
    values = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    unknown = sorted(set(overrides) - set(values))
    if unknown:
        raise ConfigError(f"{owner} has no setting(s) {', '.join(unknown)}")
    over = {
        k: tuple(v) if isinstance(v, list) and isinstance(values[k], tuple) else v
        for k, v in overrides.items()
    }
    return dataclasses.replace(cfg, **over)
