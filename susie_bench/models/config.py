"""What every model configuration shares: a frozen dataclass that round-trips through JSON.

A model directory stores its config as ``config.json`` (:mod:`susie_bench.models.checkpoint`);
:meth:`ModelConfig.to_dict` is what is written, :meth:`ModelConfig.from_dict` reads it back and
names any field this version does not know, rather than dropping it.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, TypeVar

Config = TypeVar("Config", bound="ModelConfig")


class ModelConfig:
    """A mixin for ``@dataclass(frozen=True)`` model configs."""

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON values (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls: type[Config], data: dict[str, Any]) -> Config:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {unknown}")
        return cls(**data)
