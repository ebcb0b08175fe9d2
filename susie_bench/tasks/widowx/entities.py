"""What an instruction in a WidowX scene names, for MOO's object masks
(:mod:`susie_bench.tasks.entities` says what MOO does with them).

The things the WidowX scenes hold are named by object (the body names of
:data:`susie_bench.envs.widowx.objects.OBJECTS`), so an instruction's entities are the objects
of the scene that it mentions: the first mentioned is the object of interest, the second (if
any) the target place. Directions ("to the left", "to the top of the table") are no target
places and stay in the text, as in CALVIN's grammar:

    extract_entities("put the eggplant in the pot", ("pot", "plate", "eggplant", "carrot"))
    # Entities(object="eggplant", target="pot",
    #          masked_instruction="put the object of interest in the target place")

Only the scene's objects are looked for, so "bowl" is the one bowl of scene C, and a phrase
that fits two of them goes to the object whose plain name it is ("pot" is the silver pot,
"orange pot" the orange one). The names are BridgeData-style ones people use
(:data:`OBJECT_NAMES`); an object named otherwise is not found and gets no box, as an
open-vocabulary detector would miss it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from susie_bench.tasks.entities import OBJECT_OF_INTEREST, TARGET_PLACE, Entities, masked
from susie_bench.tasks.widowx.bridge import NAMES as TRAINING_NAMES

# Names beyond those the bridge-like phrasings use (those stay as they are: they decide the
# collected data): the novel objects of scenes B and C and common synonyms.
_MORE_NAMES: dict[str, tuple[str, ...]] = {
    "eggplant": ("aubergine",),
    "carrot": ("orange carrot stick",),
    "bell_pepper": ("pepper", "capsicum"),
    "pot": ("steel pot", "saucepan", "cooking pot"),
    "orange_pot": ("orange saucepan",),
    "plate": ("dish",),
    "ceramic_bowl": ("ceramic bowl", "white bowl", "white ceramic bowl", "bowl"),
    "wooden_bowl": ("wooden bowl", "wood bowl", "brown bowl", "bowl"),
    "toothpaste": ("toothpaste", "tube of toothpaste", "toothpaste tube", "tube"),
    "crayon": ("crayon", "orange crayon", "wax crayon"),
    "sponge": ("sponge", "dish sponge"),
    "cup": ("cup", "red cup", "mug"),
    "banana": ("banana", "yellow banana"),
    "spoon": ("silver spoon",),
}
OBJECT_NAMES: dict[str, tuple[str, ...]] = {  # the training names first, each name once
    name: tuple(dict.fromkeys(TRAINING_NAMES.get(name, ()) + _MORE_NAMES.get(name, ())))
    for name in sorted(set(TRAINING_NAMES) | set(_MORE_NAMES))
}


def _phrase(name: str) -> str:
    """A name with its determiner, as a regex on word boundaries ("the  orange pot")."""
    words = r"\s+".join(re.escape(w) for w in name.split())
    return rf"\b(?:(?:the|a|an)\s+)?{words}\b"


def extract_entities(instruction: str, objects: Sequence[str]) -> Entities:
    """The object of interest and target place (object names, None where the text names
    none) of ``instruction`` in a scene holding ``objects``, and the masked instruction.

    Every name of every object is matched (case-insensitively, with its article); the
    longest matches are taken first and a match overlapping a taken one is dropped, ties going
    to the object whose plainer name (earlier in :data:`OBJECT_NAMES`) it is; each object is
    taken once. In text order the first is the object, the second the target."""
    unknown = [name for name in objects if name not in OBJECT_NAMES]
    if unknown:
        raise ValueError(f"no names for objects {unknown}; OBJECT_NAMES has {sorted(OBJECT_NAMES)}")
    text = instruction.strip()
    matches = []  # (start, end, plainness rank, scene order, object)
    for order, obj in enumerate(objects):
        for rank, name in enumerate(OBJECT_NAMES[obj]):
            for m in re.finditer(_phrase(name), text, flags=re.IGNORECASE):
                matches.append((m.start(), m.end(), rank, order, obj))
    taken: list[tuple[int, int, str]] = []
    for start, end, _, _, obj in sorted(matches, key=lambda m: (m[0] - m[1], m[2], m[3], m[0])):
        if obj in {t[2] for t in taken} or any(start < b and end > a for a, b, _ in taken):
            continue
        taken.append((start, end, obj))
    mentions = sorted(taken)[:2]
    roles = (OBJECT_OF_INTEREST, TARGET_PLACE)
    names = [obj for _, _, obj in mentions] + [None, None]
    return Entities(names[0], names[1], masked(text, [((a, b), role) for (a, b, _), role in zip(mentions, roles)]))
