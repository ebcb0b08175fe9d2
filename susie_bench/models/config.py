"""What every model configuration shares: a frozen dataclass that round-trips through JSON.

A model directory stores its config as ``config.json`` (:mod:`susie_bench.models.checkpoint`);
:meth:`ModelConfig.to_dict` is what is written, :meth:`ModelConfig.from_dict` reads it back and
names any field this version does not know, rather than dropping it. A field added after
models were shipped is listed in the config's ``LATER_FIELDS`` with its default: it is written
only when it differs from that default, so the configs (and run directories) made before it
stay byte for byte what they were.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, TypeVar

Config = TypeVar("Config", bound="ModelConfig")

# What a model's actions are: CALVIN's relative actions (in [-1, 1], gripper -1/+1), used as they
# are, as the spec says; BridgeData's (metres and radians per 0.2 s step, gripper 0..1 with 1
# open), standardised with the training data's statistics, which are saved with the weights.
ACTION_CONVENTIONS = ("calvin", "bridge")


class ModelConfig:
    """A mixin for ``@dataclass(frozen=True)`` model configs."""

    LATER_FIELDS: dict[str, Any] = {}

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON values (tuples become lists), less later fields at their default."""
        data = json.loads(json.dumps(dataclasses.asdict(self)))
        return {k: v for k, v in data.items() if k not in self.LATER_FIELDS or v != self.LATER_FIELDS[k]}

    @classmethod
    def from_dict(cls: type[Config], data: dict[str, Any]) -> Config:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {unknown}")
        return cls(**data)
