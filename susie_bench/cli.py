"""susie-bench: run the CALVIN and WidowX evaluations, print their tables, list tasks, collect play data.

    susie-bench run --agent random --env calvin-D --num-chains 1000 --workers 2 --out results/random
    susie-bench run ... --out results/random --resume       # continue a killed run
    susie-bench run ... --backend ray --address auto         # chains as tasks on a Ray cluster
    susie-bench run --protocol single-task --episodes 25 --agent random --env calvin-D --out results/t3
    susie-bench run --agent random --env widowx-A --out results/random-A   # the real-world scene A, 10 trials
    susie-bench table results/random results/susie           # Markdown + LaTeX, paper rows beside
    susie-bench subgoals runs/subgoal-cpu/checkpoints/0016000/model --env calvin-D   # 34 tasks' subgoals
    susie-bench tasks [--instructions train]
    susie-bench collect --env calvin-D --frames 100000 --workers 2 --out data/D   # CALVIN's layout
    susie-bench collect --zero-shot --frames 300000 --out data/abc_d            # ABC -> D split
    susie-bench collect --env bridge-like --trajectories 20 --out data/bridge    # WidowX demonstrations
    susie-bench collect --env video --trajectories 20 --out data/video           # captioned clips, no actions
    susie-bench export-data data/D --format lerobot --out data/D_lerobot        # LeRobotDataset v3.0
    susie-bench import-data data/D_lerobot --out data/D_again                   # and back to CALVIN's layout
    susie-bench merge-data data/abc_d data/abc_extra --out data/abc_d_all       # collections -> one dataset

Agent constructor arguments: ``--agent-kwarg key=value`` (repeatable); a value that parses as
JSON is used as such (``steps=20``, ``ckpt=null``, ``sizes=[1,2]``, ``name='"007"'``), anything
else is a string (``ckpt=runs/a.pt``). ``--agent my_module:Class`` imports from the current
directory too.

Exit status: 0 done; 1 the agent (or a worker) failed, the run is incomplete: fix the cause and
``--resume``; 2 bad arguments or settings; 130 interrupted (resumable).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import sys
from collections.abc import Sequence
from typing import Any

from susie_bench.evaluation.chain_runner import DEFAULT_TASK_SUITE
from susie_bench.evaluation.protocols import CHAINED_EP_LEN, PROTOCOLS, SINGLE_TASK_EP_LEN, TABLE_3_TASKS
from susie_bench.tasks.widowx.trials import TRIAL_STEPS as WIDOWX_TRIAL_STEPS, TRIALS_PER_TASK as WIDOWX_TRIALS

EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad input to a subcommand: printed without a traceback, exit status 2."""


def _integer(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text}")
    return value


def _positive_int(text: str) -> int:
    return _integer(text, 1)


def _non_negative_int(text: str) -> int:
    return _integer(text, 0)


def _task_list(text: str) -> tuple[str, ...]:
    """``open_drawer,turn_on_led`` -> the task names (checked against the suite by the run)."""
    tasks = tuple(name.strip() for name in text.split(","))
    if not all(tasks):
        raise argparse.ArgumentTypeError(f"expected comma-separated task names, got {text!r}")
    return tasks


def agent_kwarg(text: str) -> tuple[str, Any]:
    """``NAME=VALUE``: VALUE as JSON when it parses (``20``, ``null``, ``[1, 2]``, ``"x"``),
    else the text itself."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with NAME a Python identifier, got {text!r}")
    if not value:
        raise argparse.ArgumentTypeError(
            f"{key}= has no value; for an empty string write {key}='\"\"' (JSON), or leave the argument out")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    """--agent and --agent-kwarg, as run and serve take them."""
    parser.add_argument("--agent", required=True, help="registered agent name or module:Class")
    parser.add_argument("--agent-kwarg", type=agent_kwarg, action="append", default=[], metavar="KEY=VALUE",
                        help="agent constructor argument (repeatable; JSON values, else strings)")


def build_parser() -> argparse.ArgumentParser:
    summary, examples = __doc__.split("\n\n")[:2]
    parser = argparse.ArgumentParser(prog="susie-bench", description=summary, epilog="examples:\n" + examples,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser(
        "run", help="evaluate an agent on CALVIN's long-horizon chains, per task (SuSIE's Table 3), or in a "
                    "WidowX scene (Tables 2-4)",
        description="Evaluate an agent. --protocol chains (the default for CALVIN): CALVIN's long-horizon "
                    "evaluation, --num-chains chains of 5 instructions. --protocol single-task: SuSIE's Table 3, "
                    "--episodes episodes of each of --tasks, each one instruction from a start state where "
                    "the task is feasible, fixed by (seed, task, episode) alone, so every agent gets the same. "
                    "The WidowX scenes (--env widowx-A, widowx-B, widowx-C) run only single-task: their "
                    f"tasks, {WIDOWX_TRIALS} fixed trials each (--episodes), {WIDOWX_TRIAL_STEPS} steps per "
                    "trial (--ep-len), the paper's real-world protocol.")
    _add_agent_arguments(run)
    run.add_argument("--env", required=True,
                     help="calvin-A..calvin-D, widowx-A..widowx-C, or a registered gymnasium id")
    run.add_argument("--protocol", choices=PROTOCOLS, default=None,
                     help="chains (CALVIN's default): CALVIN's chained evaluation; single-task: per-task episodes "
                          "(Table 3; the only one, and the default, for the WidowX scenes)")
    run.add_argument("--num-chains", type=_positive_int, default=None, help="with --protocol chains (required)")
    run.add_argument("--tasks", type=_task_list, default=None, metavar="TASK,TASK,...",
                     help="with --protocol single-task: the tasks (default Table 3's: "
                          f"{','.join(TABLE_3_TASKS)}; in a WidowX scene, the scene's)")
    run.add_argument("--episodes", type=_positive_int, default=None,
                     help="with --protocol single-task: episodes per task (required in CALVIN; WidowX default "
                          f"{WIDOWX_TRIALS}, the paper's trials)")
    run.add_argument("--workers", type=_positive_int, default=None,
                     help="processes running chains (default 1); with --backend ray, Ray tasks in flight "
                          "(default: as many as the cluster runs)")
    run.add_argument("--threads", type=_positive_int, default=None,
                     help="threads per local worker for torch, BLAS and Mesa's rasteriser (default: the cores "
                          "divided among the workers, several workers each pinned to cores of its own; recorded, "
                          "and kept by --resume)")
    run.add_argument("--backend", choices=("local", "ray"), default="local",
                     help="local processes (default) or tasks on a Ray cluster (pip install 'susie_bench[ray]')")
    run.add_argument("--address", default=None,
                     help="with --backend ray: the cluster to join (auto, HOST:PORT, ray://HOST:PORT); "
                          "default: a private local instance")
    run.add_argument("--ep-len", type=_positive_int, default=None,
                     help=f"steps per instruction (default {CHAINED_EP_LEN}; with --protocol single-task "
                          f"{SINGLE_TASK_EP_LEN}, the paper's Table 3 budget; WidowX {WIDOWX_TRIAL_STEPS} per trial)")
    run.add_argument("--seed", type=_non_negative_int, default=0)
    run.add_argument("--instructions", default="eval", metavar="eval|train|FILE",
                     help="held-out phrasings (default), training paraphrases, or an instruction file")
    run.add_argument("--video", type=_non_negative_int, default=0, metavar="K",
                     help="write mp4s of the first K chains (single-task: of each task's first K episodes) "
                          "to OUT/videos")
    run.add_argument("--subgoals", type=_non_negative_int, default=0, metavar="K",
                     help="for agents that make subgoal images (susie): draw the first K chains' subgoals, one "
                          "PNG per instruction (current | subgoal | frame 20 steps later), to OUT/subgoals")
    run.add_argument("--plans", type=_non_negative_int, default=0, metavar="K",
                     help="for agents that plan with generated videos (unipi): film the first K chains' plans, one "
                          "mp4 per instruction (each generated clip beside the real frames), to OUT/plans")
    run.add_argument("--batch-size", type=_positive_int, default=None,
                     help="chains stepped in lockstep for agents with act_batch (default: the agent's)")
    run.add_argument("--out", required=True, help="output directory (must be new or empty unless --resume)")
    run.add_argument("--resume", action="store_true", help="continue the run in --out")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--task-suite", default=None, help=argparse.SUPPRESS)
    run.set_defaults(func=_run)

    table = commands.add_parser(
        "table", help="print the paper's tables of results.json files",
        description="Chained runs render as the paper's Table 1, CALVIN single-task runs as its Table 3 (CALVIN "
                    "part: slider, lightbulb, drawer, LED and average), WidowX runs as its Tables 2, 3 (real-world "
                    "part) and 4, tasks as rows and one column per agent; given several kinds, each table.")
    table.add_argument("results", nargs="+", help="results.json files or run directories")
    table.add_argument("--format", choices=("markdown", "latex", "both"), default="both")
    table.add_argument("--no-paper", action="store_true", help="leave out the paper's rows and columns")
    table.set_defaults(func=_table)

    train = commands.add_parser("train", help="train a policy, the subgoal model or UniPi's models on play data in "
                                              "CALVIN's layout",
                                description="train KIND --data DIR --out DIR ...: a policy (lcbc, gcbc, oracle-gcbc, "
                                            "moo), SuSIE's subgoal model (subgoal) or UniPi's video and inverse "
                                            "dynamics models (video, inverse-dynamics); `train KIND -h` lists its "
                                            "options")
    from susie_bench.training import add_train_commands

    add_train_commands(train)
    train.set_defaults(func=_train)

    export = commands.add_parser("export", help="copy a trained model directory with fp16 weights (for shipping)")
    export.add_argument("source", help="a model directory, e.g. RUN/checkpoints/0012000/model")
    export.add_argument("dest", help="where to write the copy")
    export.add_argument("--dtype", choices=("float16", "bfloat16", "float32"), default="float16")
    export.set_defaults(func=_export)

    subgoals = commands.add_parser(
        "subgoals", help="draw a subgoal model's subgoals for every task of a scene (CALVIN's 34 from one start "
                         "state, a WidowX scene's from their trials 0)",
        description="CALVIN: one start state (the first evaluation chain's, laid out with --seed) in --env, and the "
                    "subgoal model's image for each task's evaluation instruction. WidowX (--env widowx-A..C): each "
                    "of the scene's tasks at its trial 0 and three subgoals of its instruction. A labelled PNG grid.")
    subgoals.add_argument("checkpoint", help="a subgoal model directory (e.g. RUN/checkpoints/0016000/model)")
    subgoals.add_argument("--env", default="calvin-D", help="calvin-A..calvin-D or widowx-A..widowx-C (default calvin-D)")
    subgoals.add_argument("--out", default=None, help="the PNG to write (default: subgoals_<scene>.png beside CHECKPOINT)")
    subgoals.add_argument("--seed", type=_non_negative_int, default=0)
    subgoals.add_argument("--steps", type=_positive_int, default=None, help="DDIM steps (default: the model's)")
    subgoals.add_argument("--text-guidance", type=float, default=None, help="default: the model's")
    subgoals.add_argument("--image-guidance", type=float, default=None, help="default: the model's")
    subgoals.add_argument("--device", default="cpu")
    subgoals.set_defaults(func=_subgoals)

    tasks = commands.add_parser("tasks", help="list the tasks and their instructions")
    tasks.add_argument("--instructions", default="eval", metavar="eval|train|FILE")
    tasks.add_argument("--env", default=None, help="list this env's tasks (default CALVIN's; widowx-A: the WidowX "
                                                   "scenes' nine, the scene in the first column)")
    tasks.add_argument("--task-suite", default=None, help=argparse.SUPPRESS)
    tasks.set_defaults(func=_tasks)

    serve = commands.add_parser(
        "serve", help="serve an agent over a websocket in openpi's policy protocol (for --agent remote)",
        description="Serve an agent (registered name, module:Class or entry point) in openpi's policy protocol "
                    "(susie_bench.serving): msgpack frames over a websocket, metadata on connect, GET /healthz. "
                    "Evaluate it from anywhere with `susie-bench run --agent remote --agent-kwarg "
                    "url=ws://HOST:PORT ...`; openpi's WebsocketClientPolicy can drive it too.")
    _add_agent_arguments(serve)
    serve.add_argument("--env", default="calvin-D",
                       help="the env whose observations and actions the metadata declares (default calvin-D; "
                            "clients of another scene with the same observations and actions are accepted)")
    serve.add_argument("--host", default="127.0.0.1",
                       help="address to listen on (default 127.0.0.1, loopback only; 0.0.0.0 serves the network)")
    serve.add_argument("--port", type=_non_negative_int, default=8000, help="port (default 8000; 0 picks a free one)")
    serve.add_argument("--max-message-mb", type=_positive_int, default=64,
                       help="largest frame accepted, in MiB (default 64); a larger one closes its connection")
    serve.set_defaults(func=_serve)

    collect = commands.add_parser(
        "collect", help="record scripted data in CALVIN's dataset layout: CALVIN play data, bridge-like WidowX "
                        "demonstrations, or video-only clips",
        description="--env calvin-A..calvin-D (or --zero-shot): CALVIN play data, --frames frames. --env bridge-like: "
                    "WidowX demonstrations in the bridge-like training scenes, one instruction each (BridgeData's "
                    "kind), --trajectories of them. --env video: captioned clips of a hand moving objects, no "
                    "actions (Something-Something's kind), --trajectories clips.")
    collect.add_argument("--env", help="calvin-A..calvin-D (not with --zero-shot), bridge-like, or video")
    collect.add_argument("--frames", type=_positive_int, default=None,
                         help="CALVIN: frames to record (with --zero-shot: training frames, split evenly over A, B, C)")
    collect.add_argument("--trajectories", type=_positive_int, default=None,
                         help="bridge-like: demonstrations to record (default 20); video: clips (default 20)")
    collect.add_argument("--image-size", type=_positive_int, default=256,
                         help="bridge-like, video: side of the stored square images in pixels (default 256)")
    collect.add_argument("--max-steps", type=_positive_int, default=None,
                         help="bridge-like: step budget per demonstration (default 120); video: steps per clip "
                              "(default 40)")
    collect.add_argument("--scenes", type=_positive_int, default=16,
                         help="bridge-like: use the training scenes bridge-0 .. bridge-(N-1) (default 16)")
    collect.add_argument("--families", type=_task_list, default=None, metavar="FAMILY,...",
                         help="bridge-like: task families to draw from (default put_on,put_in,move)")
    collect.add_argument("--out", required=True, help="dataset root: writes OUT/training or OUT/validation")
    collect.add_argument("--split", choices=("training", "validation"), default="training")
    collect.add_argument("--zero-shot", action="store_true",
                         help="CALVIN's ABC->D split: training from A, B, C and validation from D")
    collect.add_argument("--val-frames", type=_non_negative_int, default=None,
                         help="with --zero-shot: validation frames from D (default frames // 10; 0: none, for a "
                              "supplement to merge beside a collection)")
    collect.add_argument("--workers", type=_positive_int, default=None,
                         help="processes recording episodes (default 1); with --backend ray, Ray tasks in flight")
    collect.add_argument("--backend", choices=("local", "ray"), default="local",
                         help="local processes (default) or one Ray task per episode")
    collect.add_argument("--address", default=None, help="with --backend ray: the cluster to join (default: local)")
    collect.add_argument("--seed", type=_non_negative_int, default=0)
    collect.add_argument("--episode-len", type=_positive_int, default=1000, help="frames per recording (default 1000)")
    collect.add_argument("--task-steps", type=_positive_int, default=360, help="step budget per task (default 360)")
    collect.add_argument("--first-index", type=_non_negative_int, default=0, help="global index of the first frame")
    collect.add_argument("--depth", action="store_true", help="also record depth_static and depth_gripper")
    collect.add_argument("--static-size", type=_positive_int, default=None,
                         help="store rgb_static at this side in pixels (default: the camera's 200)")
    collect.add_argument("--gripper-size", type=_positive_int, default=None,
                         help="store rgb_gripper at this side in pixels (default: the camera's 84)")
    collect.add_argument("--compress", action="store_true", help="zlib-compress the frame files (~2.6x smaller)")
    collect.add_argument("--coverage", type=float, default=None,
                         help="CALVIN: the share of frames to lie in labelled language windows, as in CALVIN "
                              "(default 0.35; 1 labels every completed task; fewer if the expert completes fewer)")
    collect.add_argument("--shelf-starts", type=float, default=0.0,
                         help="CALVIN: the share of recordings that start from CALVIN's evaluation start states, "
                              "blocks on the sliding-door shelf (default 0: every block on the table)")
    collect.add_argument("--favour", type=_task_list, default=(), metavar="TASK,TASK,...",
                         help="CALVIN: pick these tasks 8 times as often when feasible (a supplement's lever for the "
                              "tasks a collection has too few windows of; see merge-data)")
    collect.add_argument("--no-variation", action="store_true", help="the expert without natural variation")
    collect.add_argument("--resume", action="store_true", help="continue the collection in --out")
    collect.add_argument("--no-progress", action="store_true", help="no progress bar")
    collect.add_argument("--expert", default=None, help=argparse.SUPPRESS)  # tests: a stand-in expert module
    collect.set_defaults(func=_collect)

    export_data = commands.add_parser(
        "export-data", help="write a collection as a LeRobotDataset v3.0 (docs/lerobot.md)",
        description="One LeRobot episode per language window of DIR/SPLIT (CALVIN play data: each labelled "
                    "window; WidowX demonstrations and clips: each one), its instruction as the task; parquet "
                    "and mp4 in LeRobot v3.0's layout. Needs the lerobot extra (pyarrow, av).")
    export_data.add_argument("data", metavar="DIR", help="dataset root in CALVIN's layout (ours or CALVIN's own)")
    export_data.add_argument("--format", choices=("lerobot",), default="lerobot", help="output format (lerobot)")
    export_data.add_argument("--out", required=True, help="the LeRobot dataset directory to write (new or empty)")
    export_data.add_argument("--split", choices=("training", "validation"), default="training")
    export_data.add_argument("--fps", type=_positive_int, default=None,
                             help="frame rate recorded in the dataset (default: CALVIN 30, WidowX 5)")
    export_data.add_argument("--video-codec", choices=("libsvtav1", "h264", "hevc"), default="libsvtav1",
                             help="mp4 codec (default libsvtav1, LeRobot's: AV1, yuv420p)")
    export_data.add_argument("--crf", type=_non_negative_int, default=30,
                             help="encoder quality, lower is better (default 30, LeRobot's)")
    export_data.add_argument("--no-progress", action="store_true", help="no progress bar")
    export_data.set_defaults(func=_export_data)

    import_data = commands.add_parser(
        "import-data", help="read a LeRobotDataset v3.0 into CALVIN's layout (docs/lerobot.md)",
        description="Each LeRobot episode becomes a recording and a language window (its task as the instruction, "
                    "embedded with the bundled sentence encoder) in OUT/SPLIT, which the trainers read. Features "
                    "map to our keys by our export's record, else by our names; --map overrides.")
    import_data.add_argument("source", metavar="LEROBOT_DIR", help="a local LeRobotDataset v3.0 directory")
    import_data.add_argument("--out", required=True, help="dataset root to write OUT/SPLIT under (new or empty)")
    import_data.add_argument("--split", choices=("training", "validation"), default="training")
    import_data.add_argument("--map", action="append", default=[], metavar="FEATURE=KEY",
                             help="read our KEY (rgb_static, rgb_gripper, robot_obs, scene_obs, rel_actions, actions) "
                                  "from FEATURE; FEATURE= leaves it out (repeatable)")
    import_data.add_argument("--compress", action="store_true", help="zlib-compress the frame files")
    import_data.add_argument("--no-progress", action="store_true", help="no progress bar")
    import_data.set_defaults(func=_import_data)

    merge = commands.add_parser(
        "merge-data", help="merge collections into one dataset in CALVIN's layout (a supplement beside a collection)",
        description="Every split of the sources, recordings grouped by scene (so that each scene keeps one "
                    "contiguous range of frame ids, as CALVIN's scene_info.npy needs) and renumbered, validation "
                    "after training; frame files hard-linked, index files, language windows and manifests "
                    "rewritten. Prints the language windows per task and scene.")
    merge.add_argument("sources", nargs="+", metavar="DIR", help="dataset roots of susie-bench collect (two or more)")
    merge.add_argument("--out", required=True, help="the merged dataset root to write (new)")
    merge.add_argument("--copy", action="store_true", help="copy the frame files instead of hard-linking them "
                                                          "(another file system)")
    merge.set_defaults(func=_merge_data)
    return parser


def _merge_data(args: argparse.Namespace) -> int:
    from susie_bench.collection.calvin import format_windows_per_task, windows_per_task
    from susie_bench.data.calvin_dataset import DatasetError
    from susie_bench.data.merge import merge_collections

    try:
        out = merge_collections(args.sources, args.out, copy=args.copy)
    except (DatasetError, ValueError, FileExistsError, OSError) as e:
        raise UsageError(f"merge-data: {e}") from e
    for split in ("training", "validation"):
        if (out / split).is_dir():
            print(f"{split}: {out / split}; task windows:")
            print(format_windows_per_task(windows_per_task(out / split)))
    return 0


def _collect(args: argparse.Namespace) -> int:
    if args.env in ("bridge-like", "video"):
        return _collect_bridge(args)
    if args.frames is None:
        raise UsageError("collect: CALVIN play data needs --frames")
    if args.trajectories is not None:
        raise UsageError("collect: --trajectories goes with --env bridge-like or --env video")
    from susie_bench.collection.calvin import (
        CollectConfig,
        CollectionError,
        OutputDirError,
        collect_split,
        format_windows_per_task,
        parse_scene,
        windows_per_task,
        zero_shot_configs,
    )
    from susie_bench.tasks.calvin.language import require_encoder

    settings = {"seed": args.seed, "episode_len": args.episode_len, "depth": args.depth,
                "variation": not args.no_variation, "task_steps": args.task_steps,
                "static_size": args.static_size, "gripper_size": args.gripper_size, "compress": args.compress,
                "shelf_starts": args.shelf_starts, "favour": args.favour}
    if args.coverage is not None:
        settings["coverage"] = args.coverage
    if args.expert is not None:
        settings["expert"] = args.expert
    try:
        if args.zero_shot:
            if args.env or args.split != "training":
                raise UsageError("--zero-shot chooses the scenes and splits itself: drop --env and --split")
            val_frames = args.val_frames if args.val_frames is not None else max(1, args.frames // 10)
            configs = zero_shot_configs(args.frames, val_frames, first_index=args.first_index, **settings)
        else:
            if not args.env:
                raise UsageError("collect needs --env calvin-A..calvin-D (or --zero-shot)")
            configs = (CollectConfig(split=args.split, parts=((parse_scene(args.env), args.frames),),
                                     first_index=args.first_index, **settings),)
    except ValueError as e:
        raise UsageError(str(e)) from e
    try:  # before recording anything: the language annotations are embedded at the end
        require_encoder()
    except ImportError as e:
        raise UsageError(f"collect: {e}") from e
    from susie_bench.ray_cluster import RayUnavailable, connected

    try:
        # One Ray connection (or private instance) for every split.
        with connected(args.address) if args.backend == "ray" else contextlib.nullcontext():
            for config in configs:
                split_dir = collect_split(args.out, config, workers=args.workers, resume=args.resume,
                                          progress=not args.no_progress, backend=args.backend,
                                          address=args.address)
                print(f"{config.split}: {config.frames} frames in {split_dir}; task windows:")
                print(format_windows_per_task(windows_per_task(split_dir)))
    except (OutputDirError, RayUnavailable) as e:
        raise UsageError(str(e)) from e
    except CollectionError as e:
        return _incomplete("collection", args.out, e)
    except KeyboardInterrupt:
        return _interrupted()
    return 0


def _collect_bridge(args: argparse.Namespace) -> int:
    """``collect --env bridge-like`` (WidowX demonstrations) or ``--env video`` (clips)."""
    from susie_bench.collection.bridge import (
        DEFAULT_MAX_STEPS,
        DEFAULT_VIDEO_STEPS,
        BridgeConfig,
        CollectionError,
        OutputDirError,
        collect,
    )
    from susie_bench.tasks.calvin.language import require_encoder

    kind = "robot" if args.env == "bridge-like" else "video"
    calvin_only = [flag for flag, used in (
        ("--frames", args.frames is not None), ("--zero-shot", args.zero_shot), ("--depth", args.depth),
        ("--static-size", args.static_size is not None), ("--gripper-size", args.gripper_size is not None),
        ("--val-frames", args.val_frames is not None), ("--backend ray", args.backend != "local"))
        if used]
    if calvin_only:
        raise UsageError(f"collect --env {args.env}: {', '.join(calvin_only)} go(es) with CALVIN play data")
    if kind == "video" and args.families is not None:
        raise UsageError("collect --env video: --families goes with --env bridge-like")
    try:
        config = BridgeConfig(
            kind=kind, split=args.split, count=args.trajectories or 20, seed=args.seed, scenes=args.scenes,
            image_size=args.image_size,
            max_steps=args.max_steps or (DEFAULT_MAX_STEPS if kind == "robot" else DEFAULT_VIDEO_STEPS),
            variation=not args.no_variation, compress=args.compress,
            **({"families": args.families} if args.families else {}))
    except ValueError as e:
        raise UsageError(f"collect: {e}") from e
    try:  # before recording anything: the instructions are embedded as the index files are written
        require_encoder()
    except ImportError as e:
        raise UsageError(f"collect: {e}") from e
    try:
        split_dir = collect(args.out, config, workers=args.workers, resume=args.resume, progress=not args.no_progress)
    except OutputDirError as e:
        raise UsageError(str(e)) from e
    except CollectionError as e:
        return _incomplete("collection", args.out, e)
    except KeyboardInterrupt:
        return _interrupted()
    what = "demonstrations" if kind == "robot" else "clips"
    print(f"{config.split}: {config.count} {what} in {split_dir}")
    return 0


def _lerobot_module(command: str):
    """susie_bench.data.lerobot, once pyarrow and av (the lerobot extra) are importable."""
    try:
        import av  # noqa: F401
        import pyarrow  # noqa: F401

        from susie_bench.data import lerobot
    except ImportError as e:
        raise UsageError(f"{command} needs the lerobot extra (pip install 'susie_bench[lerobot]'): {e}") from e
    return lerobot


def _export_data(args: argparse.Namespace) -> int:
    lerobot = _lerobot_module("export-data")
    from susie_bench.data.calvin_dataset import DatasetError

    try:
        out = lerobot.export_lerobot(args.data, args.out, split=args.split, fps=args.fps,
                                     video_codec=args.video_codec, crf=args.crf, progress=not args.no_progress)
    except (lerobot.LeRobotError, DatasetError) as e:
        raise UsageError(f"export-data: {e}") from e
    except KeyboardInterrupt:
        print("\nsusie-bench: interrupted; nothing was written to --out", file=sys.stderr)
        return EXIT_INTERRUPTED
    info = json.loads((out / "meta" / "info.json").read_text())
    print(f"{out}: LeRobotDataset {info['codebase_version']}, {info['total_episodes']} episodes, "
          f"{info['total_frames']} frames, {info['total_tasks']} tasks, {info['fps']} fps")
    return 0


def _import_data(args: argparse.Namespace) -> int:
    lerobot = _lerobot_module("import-data")
    from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError

    try:
        split_dir = lerobot.import_lerobot(args.source, args.out, split=args.split,
                                           mapping=lerobot.parse_map(args.map), compress=args.compress,
                                           progress=not args.no_progress)
    except (lerobot.LeRobotError, DatasetError, ImportError) as e:
        raise UsageError(f"import-data: {e}") from e
    except KeyboardInterrupt:
        print("\nsusie-bench: interrupted; nothing was written to --out", file=sys.stderr)
        return EXIT_INTERRUPTED
    ds = CalvinDataset(split_dir.parent, split_dir.name)
    keys = ", ".join(f"{key} <- {feature}" for feature, key in ds.manifest["config"]["map"].items())
    print(f"{split_dir}: {len(ds.episodes)} recordings, {len(ds.annotations)} language windows, "
          f"{len(ds)} frames; {keys}")
    return 0


def _incomplete(what: str, out, error: Exception) -> int:
    print(f"susie-bench: {error}", file=sys.stderr)
    print(f"susie-bench: the {what} in {out} is incomplete; fix the cause and add --resume", file=sys.stderr)
    return EXIT_FAILED


def _interrupted() -> int:
    print("\nsusie-bench: interrupted; continue with the same command and --resume", file=sys.stderr)
    return EXIT_INTERRUPTED


def _cwd_on_path() -> None:
    """Let ``--agent my_module:Class`` (and ``--env my_module:Id``) import from the current
    directory, as ``python -m`` would; the console script alone does not put it on sys.path."""
    cwd = os.getcwd()
    if not any(os.path.abspath(entry or os.curdir) == cwd for entry in sys.path):
        sys.path.insert(0, cwd)


def _check_protocol_arguments(args: argparse.Namespace, fixed_trials: bool) -> None:
    """Each protocol's own arguments, and only those; ``args.protocol`` defaults to the env's
    (chains for CALVIN, single-task for the WidowX scenes, which have fixed trials)."""
    if args.protocol is None:
        args.protocol = "single-task" if fixed_trials else "chains"
    if fixed_trials and args.protocol == "chains":
        raise UsageError(f"run: {args.env} has no chained evaluation; it runs the single-task protocol "
                         "(drop --protocol chains)")
    if args.protocol == "chains":
        if args.num_chains is None:
            raise UsageError("run: --num-chains is required (or choose --protocol single-task)")
        given = [flag for flag, value in (("--tasks", args.tasks), ("--episodes", args.episodes)) if value is not None]
        if given:
            verb = "go" if len(given) > 1 else "goes"
            raise UsageError(f"run: {' and '.join(given)} {verb} with --protocol single-task")
    else:
        if args.episodes is None and not fixed_trials:
            raise UsageError("run: --protocol single-task needs --episodes (episodes per task)")
        if args.num_chains is not None:
            raise UsageError("run: --num-chains goes with --protocol chains; single-task runs take --episodes")


def _env_has_fixed_trials(env: str, task_suite: str | None) -> bool:
    """Whether the env's task suite fixes its trials (the WidowX scenes): then single-task is its
    protocol and the suite supplies the defaults."""
    from susie_bench.evaluation import resolve_env_id
    from susie_bench.evaluation.chain_runner import default_task_suite, load_task_suite

    try:
        env_id = resolve_env_id(env)
        return hasattr(load_task_suite(task_suite or default_task_suite(env_id)), "trial_start")
    except (ValueError, ImportError) as e:
        raise UsageError(f"run: {e}") from e


def _run(args: argparse.Namespace) -> int:
    from susie_bench.evaluation import (
        AgentBuildError,
        AgentError,
        EvalOptions,
        WorkerError,
        evaluate,
        evaluate_single_task,
    )
    from susie_bench.tables import markdown_table, markdown_table_3, results_row, single_task_row

    if ":" in args.agent or ":" in args.env:
        _cwd_on_path()
    fixed_trials = _env_has_fixed_trials(args.env, args.task_suite)
    _check_protocol_arguments(args, fixed_trials)
    options = EvalOptions(
        seed=args.seed, workers=args.workers, backend=args.backend, address=args.address,
        agent_kwargs=dict(args.agent_kwarg), out_dir=args.out, resume=args.resume, instructions=args.instructions,
        video=args.video, batch_size=args.batch_size, task_suite=args.task_suite, progress=not args.no_progress,
        command=args.command_line, subgoals=args.subgoals, plans=args.plans, threads=args.threads,
    )
    try:
        if args.protocol == "chains":
            result = evaluate(args.agent, args.env, args.num_chains, ep_len=args.ep_len or CHAINED_EP_LEN,
                              options=options)
        else:
            # None: the suite's defaults (Table 3's tasks and 144 steps in CALVIN; a WidowX scene's
            # tasks, 10 trials and 120 steps)
            result = evaluate_single_task(args.agent, args.env, args.episodes, tasks=args.tasks, ep_len=args.ep_len,
                                          options=options)
    except (AgentBuildError, AgentError, WorkerError) as e:
        return _incomplete("run", args.out, e)
    except KeyboardInterrupt:
        return _interrupted()
    if args.protocol == "chains":
        print(markdown_table([results_row(result.out_dir)]))
    elif fixed_trials:
        from susie_bench.real_world_tables import TABLES, markdown, our_columns

        print(markdown(TABLES[0], our_columns([result.out_dir])))
    else:
        print(markdown_table_3([single_task_row(result.out_dir)]))
    print(f"\nresults: {result.out_dir}")
    return 0


def _table(args: argparse.Namespace) -> int:
    from susie_bench import tables

    from susie_bench import real_world_tables

    include_paper = not args.no_paper
    formats = ("markdown", "latex") if args.format == "both" else (args.format,)
    try:
        chained, single_task = tables.split_by_protocol(args.results)
        real_world, single_task = real_world_tables.split_real_world(single_task)
        table_1 = tables.calvin_table(chained, include_paper) if chained else []
        table_3 = tables.table_3(single_task, include_paper) if single_task else []
        real_blocks = real_world_tables.real_world_tables(real_world, include_paper, formats) if real_world else []
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        # read_results names the path for a missing, unreadable or foreign file; the rest is a
        # results.json with the right keys but values of the wrong kind
        message = str(e) if isinstance(e, ValueError) else f"a results file is malformed ({e!r})"
        raise UsageError(f"table: {message}") from e
    note = tables.simulator_note([*table_1, *table_3], paths=True)
    if note:
        print(f"susie-bench: {note[0].lower()}{note[1:]}", file=sys.stderr)
    renderers = []
    if args.format in ("markdown", "both"):
        renderers.append((tables.markdown_table, tables.markdown_table_3))
    if args.format in ("latex", "both"):
        renderers.append((tables.latex_table, tables.latex_table_3))
    # Table 1 in every format, then Table 3 in every format.
    blocks = [render_1(table_1) for render_1, _ in renderers if table_1]
    blocks += [render_3(table_3) for _, render_3 in renderers if table_3]
    print("\n\n".join(blocks + real_blocks))
    return 0


def _train(args: argparse.Namespace) -> int:
    from susie_bench.training import options_from_namespace

    try:
        import importlib

        from susie_bench.training import TRAINER_MODULES

        train_main = importlib.import_module(TRAINER_MODULES[args.kind]).main
        from susie_bench.data.calvin_dataset import DatasetError
        from susie_bench.models.checkpoint import CheckpointError
        from susie_bench.training.common import TrainingError
    except ImportError as e:
        raise UsageError(f"train needs the agents extra (pip install 'susie_bench[agents]'): {e}") from e
    try:
        final = train_main(options_from_namespace(args))
    except (TrainingError, DatasetError, CheckpointError) as e:
        raise UsageError(f"train: {e}") from e
    except KeyboardInterrupt:
        return _interrupted()
    print(f"model: {final}")
    return 0


def _subgoals(args: argparse.Namespace) -> int:
    try:
        from susie_bench.evaluation.subgoals import task_grid
        from susie_bench.models.checkpoint import CheckpointError
    except ImportError as e:
        raise UsageError(f"subgoals needs the agents extra (pip install 'susie_bench[agents]'): {e}") from e
    try:
        path = task_grid(args.checkpoint, args.env, args.out, seed=args.seed, steps=args.steps,
                         text_guidance=args.text_guidance, image_guidance=args.image_guidance, device=args.device)
    except (CheckpointError, ValueError) as e:
        raise UsageError(f"subgoals: {e}") from e
    print(path)
    return 0


def _export(args: argparse.Namespace) -> int:
    try:
        import torch

        from susie_bench.models.checkpoint import CheckpointError
        from susie_bench.models.export import export_model_dir
    except ImportError as e:
        raise UsageError(f"export needs the agents extra (pip install 'susie_bench[agents]'): {e}") from e
    try:
        path = export_model_dir(args.source, args.dest, getattr(torch, args.dtype))
    except CheckpointError as e:
        raise UsageError(f"export: {e}") from e
    size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6
    print(f"{path}: {size:.1f} MB")
    return 0


def _tasks(args: argparse.Namespace) -> int:
    from susie_bench.evaluation.chain_runner import load_task_suite

    try:
        if args.task_suite is not None:
            suite_name = args.task_suite
        elif args.env is not None:
            from susie_bench.evaluation import resolve_env_id
            from susie_bench.evaluation.chain_runner import default_task_suite

            suite_name = default_task_suite(resolve_env_id(args.env))
        else:
            suite_name = DEFAULT_TASK_SUITE
        suite = load_task_suite(suite_name)
        phrasings = suite.instructions(args.instructions)
    except (OSError, ValueError, ImportError) as e:
        raise UsageError(str(e)) from e
    width = max(len(task.name) for task in suite.TASKS)
    print(f"{'category':>8}  {'task':<{width}}  instructions ({args.instructions})")
    for task in suite.TASKS:
        sentences = phrasings.get(task.name, [])
        first, *rest = sentences or ["(none)"]
        print(f"{task.category!s:>8}  {task.name:<{width}}  {first}")
        for sentence in rest:
            print(f"{'':>8}  {'':<{width}}  {sentence}")
    return 0


def _stop_on_sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _serve(args: argparse.Namespace) -> int:
    import logging
    import signal

    from susie_bench.serving import PolicyServer

    if ":" in args.agent or ":" in args.env:
        _cwd_on_path()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    try:
        server = PolicyServer(args.agent, dict(args.agent_kwarg), env_id=args.env, host=args.host, port=args.port,
                              max_message_bytes=args.max_message_mb * 2**20)
    except OSError as e:
        raise UsageError(f"serve: cannot listen on {args.host}:{args.port}: {e}") from e
    except (ValueError, TypeError, ImportError) as e:
        raise UsageError(f"serve: {e}") from e
    signal.signal(signal.SIGTERM, _stop_on_sigterm)  # a supervisor stopping the server: as Ctrl-C
    print(f"serving {args.agent} for {server.metadata['env']} at {server.url} (health: "
          f"http://{server.host}:{server.port}/healthz)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    # results.json records the command, so that anyone can re-run it
    args.command_line = shlex.join(["susie-bench", *argv])
    from susie_bench.evaluation import RunConfigError

    try:
        return args.func(args)
    except (RunConfigError, UsageError) as e:
        print(f"susie-bench: error: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
