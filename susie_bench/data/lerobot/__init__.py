"""Our collections as LeRobotDataset v3.0, and LeRobot datasets back into CALVIN's layout
(torch-free: pyarrow for parquet, PyAV for mp4; ``pip install 'susie_bench[lerobot]'``).

    from susie_bench.data.lerobot import export_lerobot, import_lerobot
    export_lerobot("data/D", "data/D_lerobot")               # susie-bench export-data data/D --out data/D_lerobot
    import_lerobot("data/D_lerobot", "data/D_again")         # susie-bench import-data data/D_lerobot --out data/D_again

:mod:`~susie_bench.data.lerobot.v3` is the on-disk format (LeRobot's own layout, file roll-over,
statistics, video), :mod:`~susie_bench.data.lerobot.features` which of our keys map to which
features, :mod:`~susie_bench.data.lerobot.export` and :mod:`~susie_bench.data.lerobot.importer`
the two directions. docs/lerobot.md has the whole story.
"""

from susie_bench.data.lerobot.export import export_lerobot
from susie_bench.data.lerobot.importer import import_lerobot, parse_map
from susie_bench.data.lerobot.v3 import LeRobotError

__all__ = ["LeRobotError", "export_lerobot", "import_lerobot", "parse_map"]
