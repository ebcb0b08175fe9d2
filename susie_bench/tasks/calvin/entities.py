"""What a CALVIN instruction names, for MOO's object masks (:mod:`susie_bench.tasks.entities`
says what MOO does with them). :func:`extract_entities` finds them from the
text alone (the agent sees nothing else), with a small phrase grammar that covers every bundled
phrasing of the 34 tasks and generalises to similar wordings:

    task family                          object           target
    rotate_/push_/lift_<colour>_block_*  "<colour> block" None
    move_slider_left / _right            "sliding door"   None
    open_drawer / close_drawer           "drawer handle"  None
    turn_on_ / turn_off_lightbulb        "switch"         None
    turn_on_ / turn_off_led              "button"         None
    place_in_slider                      "block"          "shelf"
    place_in_drawer, push_into_drawer    "block"          "drawer"
    stack_block                          "block"          "block"
    unstack_block                        "block"          None

Choices behind the table:

* The object is what the gripper touches, since that is what MOO's mask is for: the drawer's
  handle for "open the drawer", the switch for "turn on the lamp" and the button for "turn on
  the LED" (the lights sit out of reach on the cabinet top; the text names the light or its
  control, and either names the control here).
* Directions ("to the left"), a lifted block's surface ("off the table", "out of the drawer")
  and the stack a block comes off are not target places: they stay in the instruction.
* "block" alone (place, stack, unstack, push into the drawer) leaves which block to the state;
  :mod:`susie_bench.envs.calvin.segmentation` resolves it (the held block, the top of a stack,
  the block on the table), and the stack target is the other block nearest below.

Names are canonical (:data:`ENTITY_NAMES`, the entities the ground-truth detector knows),
whatever synonym the text uses ("cube", "brick",
"cupboard", "lever", "yellow lamp"), so the detector gets one query per entity.
"""

from __future__ import annotations

import re

# ENTITY_NAMES: the names this module returns, those the ground-truth detector knows.
from susie_bench.envs.calvin.segmentation import BLOCK, BLOCK_ENTITIES, ENTITY_NAMES  # noqa: F401
from susie_bench.tasks.entities import OBJECT_OF_INTEREST, TARGET_PLACE, Entities, Span, masked


# -- phrase grammar (all matched case-insensitively, on word boundaries) --------------------------
_NOUN_BLOCK = r"(?:block|cube|brick)"
_COLORS = "|".join(entity.split()[0] for entity in BLOCK_ENTITIES)  # red|blue|pink
_COLOR_BLOCK = rf"\b(?:the\s+)?(?P<color>{_COLORS})\s+{_NOUN_BLOCK}\b"
# One block, with its determiner and at most one modifier ("the held cube", "another block",
# "a second block", "the table block"); "the other one" / "the lower one" also name a block.
_ONE_BLOCK = (
    rf"\b(?:(?:the|a|an|your|another)\s+)?(?:(?:held|grasped|top|upper|lower|other|second|different|table)\s+)?"
    rf"{_NOUN_BLOCK}\b|\bthe\s+(?:other|lower)\s+one\b"
)
_TOP_BLOCK = rf"\bthe\s+(?:top|upper)\s+{_NOUN_BLOCK}\b"
# Several blocks at once: "blocks", "the stacked blocks", "a tower of two blocks", "the block
# tower", "the stack of blocks", "the stack", "the pile".
_BLOCKS = (
    r"\b(?:(?:the|a)\s+)?tower\s+of\s+(?:two\s+)?(?:blocks|cubes)\b|\bthe\s+block\s+tower\b"
    r"|\bthe\s+stack\s+of\s+(?:blocks|cubes)\b|\bthe\s+(?:stack|pile)\b"
    r"|\b(?:the\s+)?(?:stacked\s+)?(?:blocks|cubes)\b"
)
# The two blocks of a stack to build, named at once: "stack blocks", "a tower of two blocks".
_PAIR = r"\b(?:the\s+)?(?:two\s+)?(?:blocks|cubes)\b"
# "place it in the open drawer": the held block named by a pronoun after a placing verb.
_PLACED_IT = r"\b(?:place|put|set|drop|lay|store|release)\s+(?P<it>it)\b"
_UNSTACK_CUE = (
    rf"\b(?:unstack|apart|separate|knock\s+down|break\s+up|dismantle|remove)\b|\b(?:top|upper)\s+{_NOUN_BLOCK}\b"
    r"|\boff\s+the\s+(?:stack|pile|other|lower)\b"
)
_DRAWER_PLACE = r"\b(?:the\s+)?(?:open\s+)?drawer\b"
_DRAWER_PART = r"\b(?:the\s+)?drawer(?:\s+(?:handle|front))?\b"
_SHELF = r"\b(?:the\s+)?(?:open\s+part\s+of\s+the\s+)?(?:(?:cabinet|sliding)\s+)?(?:shelf|cupboard|cabinet|slider)\b"
_DOOR = (
    r"\b(?:(?:the|its)\s+)?(?:(?:cabinet|cupboard|sliding)\s+)?(?:door|panel)"
    r"(?:\s+of\s+the\s+(?:shelf|cabinet|cupboard))?\b"
    r"|\b(?:the\s+)?slider\b"
)
# The LED and the button that toggles it; "green light" / "green lamp" is the LED.
_LED = r"\b(?:the\s+)?(?:green\s+)?led\b|\b(?:the\s+)?green\s+(?:light|lamp)\b"
_BUTTON = r"\b(?:the\s+)?button\b"
# The lightbulb and the switch; "switch" is a noun only after "the" ("switch the lamp on").
_LIGHTBULB = r"\b(?:the\s+)?(?:yellow\s+)?(?:light\s*bulb|bulb|lamp)\b"
_SWITCH = r"\bthe\s+switch\b|\b(?:the\s+)?lever\b"

def _find(pattern: str, text: str) -> list[re.Match]:
    return list(re.finditer(pattern, text, flags=re.IGNORECASE))


def _first(pattern: str, text: str, taken: list[Span] = ()) -> re.Match | None:
    """The first match of ``pattern`` that overlaps none of the ``taken`` spans."""
    for match in _find(pattern, text):
        if all(match.end() <= a or match.start() >= b for a, b in taken):
            return match
    return None


def _span(match: re.Match) -> Span:
    return match.span()


def _held_block_span(text: str, place: re.Match) -> Span:
    """Where the block being placed is named: a block phrase, else "it" after a placing verb,
    else a phrase naming several blocks."""
    one = _first(_ONE_BLOCK, text, [_span(place)])
    if one:
        return _span(one)
    it = _first(_PLACED_IT, text)
    if it:
        return it.span("it")
    return _span(_first(_BLOCKS, text))


def extract_entities(instruction: str) -> Entities:
    """The object of interest, target place and masked instruction of ``instruction``.

    The task family is read from the phrases it contains, in this order: a coloured block;
    another block phrase (or "put it ..."), whose target is the drawer, the shelf, none for
    unstacking, else a second block; the drawer; the sliding door; the LED or button; the
    lightbulb or switch. An instruction that names none of these gives (None, None) and is
    returned unchanged.
    """
    text = instruction.strip()
    colored = _first(_COLOR_BLOCK, text)
    if colored:
        name = f"{colored.group('color').lower()} block"
        return Entities(name, None, masked(text, [(_span(colored), OBJECT_OF_INTEREST)]))
    if _first(_ONE_BLOCK, text) or _first(_BLOCKS, text) or _first(_PLACED_IT, text):
        return _block_family(text)
    for pattern, name in ((_DRAWER_PART, "drawer handle"), (_DOOR, "sliding door")):
        match = _first(pattern, text)
        if match:
            return Entities(name, None, masked(text, [(_span(match), OBJECT_OF_INTEREST)]))
    for light, control, name in ((_LED, _BUTTON, "button"), (_LIGHTBULB, _SWITCH, "switch")):
        # The control is the object; the light stands for it only when the control is unnamed.
        control_match, light_match = _first(control, text), _first(light, text)
        match = control_match or light_match
        if match:
            return Entities(name, None, masked(text, [(_span(match), OBJECT_OF_INTEREST)]))
    return Entities(None, None, text)


def _block_family(text: str) -> Entities:
    """Placing, pushing into the drawer, stacking and unstacking a block not named by colour."""
    for pattern, target in ((_DRAWER_PLACE, "drawer"), (_SHELF, "shelf")):
        place = _first(pattern, text)
        if place:
            obj = _held_block_span(text, place)
            return Entities(BLOCK, target, masked(text, [(obj, OBJECT_OF_INTEREST), (_span(place), TARGET_PLACE)]))
    if _first(_UNSTACK_CUE, text):
        # The block taken off: "the top block" if named, else the stack as a whole.
        obj = _first(_TOP_BLOCK, text) or _first(_BLOCKS, text) or _first(_ONE_BLOCK, text)
        return Entities(BLOCK, None, masked(text, [(_span(obj), OBJECT_OF_INTEREST)]))
    collective = _first(_PAIR, text)
    if collective:  # "stack blocks", "build a tower of two blocks": one phrase names both
        both = f"{OBJECT_OF_INTEREST} and {TARGET_PLACE}"
        return Entities(BLOCK, BLOCK, masked(text, [(_span(collective), both)]))
    obj = _first(_ONE_BLOCK, text)
    target = _first(_ONE_BLOCK, text, [_span(obj)])
    replacements = [(_span(obj), OBJECT_OF_INTEREST)]
    if target:
        replacements.append((_span(target), TARGET_PLACE))
    return Entities(BLOCK, BLOCK, masked(text, replacements))
