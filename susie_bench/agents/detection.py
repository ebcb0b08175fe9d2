"""Object detection for MOO-style agents: boxes of an instruction's entities, and the mask image
the policy sees (Stone et al., "Open-World Object Manipulation using Pre-trained
Vision-Language Models").

* :class:`Detector`: the protocol, ``boxes(obs, env, entities) -> {"object": box, "target": box}``
  and ``confusable(env, name)`` (what the detector may mistake ``name`` for), with boxes in
  pixels of the static camera image (see :mod:`susie_bench.envs.boxes`
  for the box convention) and None where the entity is not found. ``env`` is the unwrapped
  env for detectors that read the simulator and may be None for those that read pixels only.
* :class:`GroundTruthDetector`: exact boxes from segmentation rendering (the SuSIE paper's
  evaluation gave MOO ground-truth masks); one render per call serves both entities.
  :class:`WidowXGroundTruthDetector` is the same for the WidowX scenes, whose entities are
  their objects (:mod:`susie_bench.tasks.widowx.entities`).
* :class:`PerturbedDetector`: wraps another detector and errs as an open-vocabulary detector
  does: jittered boxes, misses, and now and then the box of another object of the same kind.
* :func:`mask_image`: MOO's extra image channel, 1.0 at the object, 0.5 at the target (defined
  with the boxes in :mod:`susie_bench.envs.boxes`, so the data layer can draw
  masks too without importing agents).
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from susie_bench.envs.boxes import Box, BoxNoise, jittered_box
from susie_bench.envs.boxes import mask_image  # noqa: F401 - part of this module's API
from susie_bench.envs.calvin.segmentation import BLOCK, BLOCK_ENTITIES, STATIC_IMAGE_SIZE, EntityLocator
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.envs.widowx.segmentation import ObjectLocator
from susie_bench.tasks.entities import Entities

ROLES = ("object", "target")
# Entities a detector may take for one another: the blocks among themselves, and furniture
# parts that share a shape or a role (both handles, both lights, both controls, both places
# a block is put). A "block" query may come back with any block other than the true one.
CONFUSABLE: dict[str, tuple[str, ...]] = {
    **{entity: tuple(other for other in BLOCK_ENTITIES if other != entity) for entity in BLOCK_ENTITIES},
    BLOCK: tuple(BLOCK_ENTITIES),
    "drawer handle": ("sliding door",), "sliding door": ("drawer handle",),
    "lightbulb": ("led",), "led": ("lightbulb",),
    "switch": ("button",), "button": ("switch",),
    "drawer": ("shelf",), "shelf": ("drawer",),
}


@runtime_checkable
class Detector(Protocol):
    def boxes(self, obs: Mapping[str, np.ndarray], env: Any | None, entities: Entities) -> dict[str, Box | None]: ...

    def confusable(self, env: Any | None, name: str) -> tuple[str, ...]: ...


def image_size(obs: Mapping[str, np.ndarray] | None,
               default: int | tuple[int, int] = STATIC_IMAGE_SIZE) -> tuple[int, int]:
    """(height, width) of the observation's static camera image, ``default`` if it has none."""
    if obs is not None and "rgb_static" in obs:
        return tuple(int(v) for v in np.shape(obs["rgb_static"])[:2])
    return (default, default) if isinstance(default, int) else tuple(default)


class GroundTruthDetector:
    """Boxes from the simulator's segmentation of the static camera (needs the unwrapped env).

    ``size``: the image the boxes refer to, default the observation's ``rgb_static`` size.
    Keeps one :class:`EntityLocator` (and GL context) per env it has seen, dropped with the env.
    """

    locator_class: type = EntityLocator

    def __init__(self, size: int | tuple[int, int] | None = None, min_pixels: int = 1):
        self.size = size
        self.min_pixels = min_pixels
        self._locators: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def default_size(self, env: Any) -> int | tuple[int, int]:
        """The image side the boxes refer to when neither ``size`` nor an observation says."""
        return STATIC_IMAGE_SIZE

    def locator(self, env: Any, obs: Mapping[str, np.ndarray] | None = None):
        if env is None:
            raise ValueError(f"{type(self).__name__} needs the env (it reads the simulator, not the pixels)")
        env = getattr(env, "unwrapped", env)
        size = image_size(obs, self.default_size(env)) if self.size is None else image_size(None, self.size)
        locator = self._locators.get(env)
        if locator is None or locator.size != size or locator.model is not env.model:
            if locator is not None:
                locator.close()
            locator = self.locator_class(env.model, size, self.min_pixels)
            self._locators[env] = locator
        return locator

    def boxes(self, obs: Mapping[str, np.ndarray], env: Any | None, entities: Entities) -> dict[str, Box | None]:
        locator = self.locator(env, obs)
        object_box, target_box = locator.boxes(getattr(env, "unwrapped", env), entities.object, entities.target)
        return {"object": object_box, "target": target_box}

    def confusable(self, env: Any | None, name: str) -> tuple[str, ...]:
        """The entities a detector may take ``name`` for (:data:`CONFUSABLE`)."""
        return CONFUSABLE.get(name, ())

    def close(self) -> None:
        for locator in list(self._locators.values()):
            locator.close()
        self._locators.clear()


class WidowXGroundTruthDetector(GroundTruthDetector):
    """Boxes of a WidowX scene's objects from the simulator's segmentation of its camera (needs
    the unwrapped :class:`~susie_bench.envs.widowx.env.WidowXEnv`); entities are object names.
    ``size``: the image the boxes refer to, default the env's camera image. One
    :class:`~susie_bench.envs.widowx.segmentation.ObjectLocator` per env, as its base."""

    locator_class = ObjectLocator

    def default_size(self, env: Any) -> tuple[int, int]:
        space = env.observation_space.spaces.get("rgb_static")
        return tuple(space.shape[:2]) if space is not None else (256, 256)

    def boxes(self, obs: Mapping[str, np.ndarray] | None, env: Any | None, entities: Entities) -> dict[str, Box | None]:
        found = self.locator(env, obs).boxes(getattr(env, "unwrapped", env), (entities.object, entities.target))
        return {role: found.get(getattr(entities, role)) for role in ROLES}

    def confusable(self, env: Any | None, name: str) -> tuple[str, ...]:
        """The scene's other objects of the same kind (containers with containers, things with
        things): what an open-vocabulary detector mixes up on a tabletop."""
        holds = OBJECTS[name].receptacle is not None
        objects = getattr(env, "unwrapped", env).scene.objects
        return tuple(o for o in objects if o != name and (OBJECTS[o].receptacle is not None) == holds)


class PerturbedDetector:
    """``base``'s boxes with an open-vocabulary detector's errors, each role independently:

    * miss (probability ``miss_rate``): no box;
    * wrong object (``wrong_object_rate``): the box of an entity ``base.confusable`` names (for
      CALVIN :data:`CONFUSABLE`), visible in the scene, instead (one more ``base`` call, only
      when this fires; kept if none is visible);
    * jitter (always): the centre moves by a normal ``jitter`` x the box's width and height
      (per axis), and each side length is scaled by ``exp(normal(size_jitter))``; the box is
      clipped to the image and is a miss if nothing of it is left.

    Defaults are assumptions, not measurements on this scene: roughly OWL-ViT on small
    objects in a 200 px simulator image, where boxes of a found object land with IoU ~0.7-0.8
    (a centre error of ~10% of the box, size errors of ~20%), a query misses about one frame
    in ten (thin handles, the LED bar, a block half hidden by the gripper), and same-shape
    objects that differ only in colour or position (red vs pink block) are mixed up about one
    time in twenty.

    Seeded: the same ``rng`` seed and the same calls give the same boxes (a fixed number of
    draws per role and call, whatever happens to the box).
    """

    def __init__(self, base: Detector, rng: np.random.Generator | int | None = None, *, jitter: float = BoxNoise.jitter,
                 size_jitter: float = BoxNoise.size_jitter, miss_rate: float = BoxNoise.miss_rate,
                 wrong_object_rate: float = BoxNoise.wrong_object_rate,
                 size: int | tuple[int, int] | None = None):
        for name, rate in (("miss_rate", miss_rate), ("wrong_object_rate", wrong_object_rate)):
            if not 0.0 <= rate <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {rate}")
        if jitter < 0 or size_jitter < 0:
            raise ValueError(f"jitter and size_jitter must be >= 0, got {jitter}, {size_jitter}")
        self.base = base
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.jitter, self.size_jitter = float(jitter), float(size_jitter)
        self.miss_rate, self.wrong_object_rate = float(miss_rate), float(wrong_object_rate)
        self.size = size

    def boxes(self, obs: Mapping[str, np.ndarray], env: Any | None, entities: Entities) -> dict[str, Box | None]:
        true = self.base.boxes(obs, env, entities)
        h, w = image_size(obs) if self.size is None else image_size(None, self.size)
        out = {}
        for role in ROLES:
            u_miss, u_wrong, u_pick = self.rng.random(3)
            noise = self.rng.normal(size=4)
            box, name = true[role], getattr(entities, role)
            if box is None or u_miss < self.miss_rate:
                out[role] = None
                continue
            if u_wrong < self.wrong_object_rate:
                box = self._confused_box(obs, env, name, box, u_pick)
            out[role] = jittered_box(box, noise, self.jitter, self.size_jitter, w, h)
        return out

    def _confused_box(self, obs, env, name: str, true_box: Box, u_pick: float) -> Box:
        """The box of an entity confusable with ``name`` (not the true one), or ``true_box``
        if none is visible. Candidates are asked of ``base`` two at a time, as an object and
        a target, so any detector works as the base."""
        candidates = self.base.confusable(env, name)
        found = []
        for k in range(0, len(candidates), 2):
            pair = list(candidates[k:k + 2]) + [None]
            alt = self.base.boxes(obs, env, Entities(pair[0], pair[1], ""))
            found += [alt[role] for role in ROLES if alt[role] is not None and alt[role] != true_box]
        if not found:
            return true_box
        return found[min(int(u_pick * len(found)), len(found) - 1)]
