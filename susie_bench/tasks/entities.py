"""What an instruction names, for MOO's object masks (Stone et al., "Open-World Object
Manipulation using Pre-trained Vision-Language Models"): the shared record and masking.

MOO conditions its policy on a mask marking the *object of interest* (what the robot acts on)
and the *target place* (where it goes), and on the instruction with those two phrases replaced
by :data:`OBJECT_OF_INTEREST` / :data:`TARGET_PLACE`. Each suite finds them its own way
(:mod:`susie_bench.tasks.calvin.entities`, :mod:`susie_bench.tasks.widowx.entities`).
"""

from __future__ import annotations

from dataclasses import dataclass

OBJECT_OF_INTEREST = "the object of interest"
TARGET_PLACE = "the target place"

Span = tuple[int, int]


@dataclass(frozen=True)
class Entities:
    """The object of interest and target place an instruction names (the suite's canonical
    names, the ones its ground-truth detector knows; None where the task has none) and the
    masked instruction."""

    object: str | None
    target: str | None
    masked_instruction: str


def masked(text: str, replacements: list[tuple[Span, str]]) -> str:
    """``text`` with each span replaced (spans do not overlap)."""
    for (start, end), phrase in sorted(replacements, reverse=True):
        text = text[:start] + phrase + text[end:]
    return text
