"""The WidowX data (:mod:`susie_bench.collection.bridge`) as torch training samples.

    from susie_bench.data.bridge_dataset import bridge_dataset
    robot = bridge_dataset("data/bridge")            # rgb_static, goal_rgb_static, actions (4, 7), robot_obs, ...
    video = bridge_dataset("data/video")             # rgb_static, goal_rgb_static, instruction: no actions
    both = torch.utils.data.ConcatDataset([robot_subgoals, video])  # co-training, with action_key=None below

Both kinds are :class:`~susie_bench.data.torch_dataset.CalvinTrainingDataset` samples over
CALVIN's layout; the split's manifest says whether it has actions, and the keys follow: the
robot data's ``actions`` (BridgeData's 7-d actions) and ``robot_obs``, none for the clips.
Every trajectory is one labelled window, so by default every frame is a sample
(``labelled_only``), its goal ``k`` frames ahead with ``k`` uniform in ``goal_range`` (SuSIE's
subgoal horizon on Bridge and human video, 11 to 13) and clipped to the trajectory's end.
``actions=False`` drops the actions of robot data too (a subgoal model's pairs, which then
batch with the clips').
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import DatasetError

SUBGOAL_K_RANGE = (11, 14)  # SuSIE on BridgeData and Something-Something: k in [11, 14)


WIDOWX_FORMATS = {"bridge": "robot", "video": "video"}  # manifest format -> split kind


def collection_format(root: str | os.PathLike, split: str = "training") -> str | None:
    """The split's manifest ``format``: ``"calvin"``, ``"bridge"`` (WidowX robot data) or
    ``"video"`` (clips); None for data without a manifest (CALVIN's own)."""
    path = Path(root) / split / calvin_format.MANIFEST_FILE
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text()).get("format")
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: unreadable collection manifest ({e})") from None


def is_widowx_data(root: str | os.PathLike, split: str = "training") -> bool:
    return collection_format(root, split) in WIDOWX_FORMATS


def split_kind(root: str | os.PathLike, split: str = "training") -> str:
    """``"robot"`` or ``"video"``: what :mod:`susie_bench.collection.bridge` recorded there."""
    kind = collection_format(root, split)
    if kind not in WIDOWX_FORMATS:
        path = Path(root) / split / calvin_format.MANIFEST_FILE
        raise DatasetError(f"{path}: no collection manifest" if kind is None else
                           f"{path}: format {kind!r} is not WidowX data (bridge or video)")
    return WIDOWX_FORMATS[kind]


def action_convention(root: str | os.PathLike, split: str = "training") -> str:
    """``"bridge"`` for bridge-like robot data (BridgeData's actions, the WidowX state), else
    ``"calvin"`` (our CALVIN collections, and CALVIN's own data, which has no manifest); a
    DatasetError for video clips, which have no actions to learn."""
    kind = collection_format(root, split)
    if kind == "video":
        raise DatasetError(f"{Path(root) / split / calvin_format.MANIFEST_FILE}: video clips have no actions; a "
                           "policy learns from robot data (a bridge-like collection)")
    return "bridge" if kind == "bridge" else "calvin"


def bridge_dataset(root: str | os.PathLike, split: str = "training", *, actions: bool = True,
                   goal_range: tuple[int, int] = SUBGOAL_K_RANGE, labelled_only: bool = True, **kwargs: Any):
    """A :class:`~susie_bench.data.torch_dataset.CalvinTrainingDataset` over a WidowX split,
    its keys chosen by the split's kind (``kwargs`` go to the dataset)."""
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    robot = split_kind(root, split) == "robot"
    with_actions = robot and actions
    return CalvinTrainingDataset(root, split, goal_range=goal_range, labelled_only=labelled_only,
                                 image_keys=kwargs.pop("image_keys", ("rgb_static",)),
                                 goal_keys=kwargs.pop("goal_keys", ("rgb_static",)),
                                 action_key="actions" if with_actions else None,
                                 state_key="robot_obs" if with_actions else None, **kwargs)
