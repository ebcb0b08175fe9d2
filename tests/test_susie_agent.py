"""The SuSIE agent: when it makes subgoals, batching, its errors, the subgoal pictures of a run
and of the ``subgoals`` command, and SuSIE's rows in the tables."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_subgoal import fake_tokens  # noqa: E402

from susie_bench.agents.susie import SusieAgent  # noqa: E402
from susie_bench.cli import main as cli  # noqa: E402
from susie_bench.evaluation import RunConfigError, evaluate  # noqa: E402
from susie_bench.models.checkpoint import CheckpointError  # noqa: E402
from susie_bench.models.diffusion_policy import DiffusionPolicy  # noqa: E402
from susie_bench.models.diffusion_policy import named_config as policy_config  # noqa: E402
from susie_bench.models.subgoal import SubgoalModel, named_config  # noqa: E402
from susie_bench import text_encoder  # noqa: E402


@pytest.fixture(autouse=True)
def no_minilm(tmp_path, monkeypatch):
    monkeypatch.setenv("SUSIE_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(text_encoder, "_encode_tokens", fake_tokens)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("susie")
    torch.manual_seed(0)
    policy = DiffusionPolicy(policy_config("tiny", "goal"))
    for p in policy.parameters():  # the goal image must matter to the actions
        torch.nn.init.normal_(p, std=0.2)
    subgoal = SubgoalModel.from_config(named_config("tiny"), embed_tokens=fake_tokens)
    return {"subgoal": str(subgoal.save_pretrained(root / "subgoal", {})),
            "policy": str(policy.save_pretrained(root / "policy", {}))}


def fake_obs(seed: int) -> dict[str, np.ndarray]:
    return {"rgb_static": np.random.default_rng(seed).integers(0, 256, (200, 200, 3), dtype=np.uint8)}


class SampleSpy:
    """Records the batch size of every subgoal sampler call."""

    def __init__(self, agent: SusieAgent, monkeypatch):
        self.sizes: list[int] = []
        sample = agent.subgoal_model.sample

        def spy(images, instructions, *args, **kwargs):
            self.sizes.append(len(images))
            return sample(images, instructions, *args, **kwargs)

        monkeypatch.setattr(agent.subgoal_model, "sample", spy)


def test_subgoals_come_at_every_instruction_and_every_20_steps(checkpoints, monkeypatch):
    agent = SusieAgent(**checkpoints)
    spy = SampleSpy(agent, monkeypatch)
    agent.seed(3)
    agent.reset("open the drawer")
    made = []
    for t in range(45):
        agent.act(fake_obs(t))
        if agent.new_subgoal() is not None:
            made.append(t)
    agent.reset("turn on the led")  # a new instruction: a new subgoal at once, then every 20 steps
    for t in range(45, 70):
        agent.act(fake_obs(t))
        if agent.new_subgoal() is not None:
            made.append(t)
    assert made == [0, 20, 40, 45, 65] and spy.sizes == [1] * 5
    subgoal = agent.new_subgoal() if made[-1] == 69 else agent._slot(0)["subgoal"]
    assert subgoal.dtype == torch.uint8 and tuple(subgoal.shape) == (3, 32, 32)  # the policy's goal size
    every = SusieAgent(**checkpoints, subgoal_every=7)
    every.reset("open the drawer")
    assert [t for t in range(15) if every.act(fake_obs(t)) is not None and every.new_subgoal() is not None] == [0, 7, 14]


def test_act_batch_equals_act_per_slot_to_the_bit_with_one_sampler_call_per_subgoal(checkpoints, monkeypatch):
    instructions = ["open the drawer", "push the block left", "turn on the led"]
    starts = [0, 0, 5]  # slot 2's instruction starts later, so its subgoals come at other steps
    batched = SusieAgent(**checkpoints, deterministic=False)
    spy = SampleSpy(batched, monkeypatch)
    for slot in range(3):
        batched.seed(10 + slot, slot=slot)
    together, subgoals = {}, {}
    for t in range(26):
        slots = [s for s in range(3) if t >= starts[s]]
        for s in slots:
            if t == starts[s]:
                batched.reset(instructions[s], slot=s)
        actions = batched.act_batch([fake_obs(100 * s + t) for s in slots], slots)
        for s, action in zip(slots, actions):
            together[s, t] = action
            if batched.new_subgoal(s) is not None:
                subgoals[s, t] = batched.new_subgoal(s)
    # one sampler call per subgoal: its rounding must not depend on how many are due at once
    assert spy.sizes == [1] * 6 and sorted(subgoals) == [(0, 0), (0, 20), (1, 0), (1, 20), (2, 5), (2, 25)]
    for s in range(3):
        alone = SusieAgent(**checkpoints, deterministic=False)
        alone.seed(10 + s)
        alone.reset(instructions[s])
        for t in range(starts[s], 26):
            # the same noise per slot, and the same rounding whatever else is in the batch
            np.testing.assert_array_equal(alone.act(fake_obs(100 * s + t)), together[s, t])
            if (s, t) in subgoals:
                np.testing.assert_array_equal(alone.new_subgoal(), subgoals[s, t])


def test_missing_shipped_checkpoints_are_named_with_the_command_that_makes_them(checkpoints, monkeypatch):
    from susie_bench.agents import policy_agent

    monkeypatch.setattr(policy_agent, "SHIPPED_CHECKPOINTS", "no-checkpoints-here")  # as if none were shipped
    with pytest.raises(CheckpointError) as error:
        SusieAgent()
    message = str(error.value)
    assert "subgoal-cpu" in message and "gcbc-cpu" in message
    assert "susie-bench train subgoal --data data/abc_d --config cpu --out runs/subgoal-cpu" in message
    assert "susie-bench train gcbc --data data/abc_d --config cpu --out runs/gcbc-cpu" in message
    with pytest.raises(CheckpointError, match="subgoal-cpu") as error:
        SusieAgent(policy=checkpoints["policy"])
    assert "gcbc-cpu" not in str(error.value)
    with pytest.raises(CheckpointError, match="needs 'goal'"):
        lcbc = DiffusionPolicy(policy_config("tiny", "language")).save_pretrained(Path(checkpoints["policy"]).parent / "l", {})
        SusieAgent(subgoal=checkpoints["subgoal"], policy=lcbc)


def test_a_run_draws_each_instructions_subgoals(checkpoints, tmp_path):
    out = tmp_path / "run"
    result = evaluate("susie", "calvin-D", 2, ep_len=25, agent_kwargs=dict(checkpoints), out_dir=out,
                      progress=False, subgoals=1)
    assert [c["status"] for c in result.chains] == ["ok", "ok"]
    task = result.chains[0]["tasks"][0]
    assert sorted(p.name for p in (out / "subgoals").iterdir()) == [f"chain_0000_1_{task}.png"]  # chain 0 only
    import cv2

    picture = cv2.imread(str(out / "subgoals" / f"chain_0000_1_{task}.png"))
    assert picture.shape[1] == 3 * 192 and picture.shape[0] > 2 * 192  # 2 strips: steps 0 and 20 of 25
    with pytest.raises(RunConfigError, match="makes no subgoal images"):
        evaluate("random", "calvin-D", 1, ep_len=2, out_dir=tmp_path / "r", progress=False, subgoals=1)
    with pytest.raises(RunConfigError, match="more chains than the run has"):
        evaluate("susie", "calvin-D", 1, ep_len=2, agent_kwargs=dict(checkpoints), out_dir=tmp_path / "r2",
                 progress=False, subgoals=2)


def test_susie_rows_in_tables_1_and_3(checkpoints, tmp_path, capsys):
    kwargs = [arg for key, value in checkpoints.items() for arg in ("--agent-kwarg", f"{key}={value}")]
    assert cli(["run", "--agent", "susie", *kwargs, "--env", "calvin-D", "--num-chains", "1", "--ep-len", "3",
                "--subgoals", "1", "--out", str(tmp_path / "chains"), "--no-progress"]) == 0
    assert cli(["run", "--protocol", "single-task", "--episodes", "1", "--ep-len", "3", "--agent", "susie", *kwargs,
                "--env", "calvin-D", "--out", str(tmp_path / "t3"), "--no-progress"]) == 0
    capsys.readouterr()
    assert cli(["table", str(tmp_path / "chains"), str(tmp_path / "t3")]) == 0
    table = capsys.readouterr().out
    label = next(line.split(" | ")[0].lstrip("| ") for line in table.splitlines() if line.startswith("| susie"))
    assert label.startswith("susie (policy=") and ", subgoal=" in label  # the run's models name its method
    assert f"| {label} | ours | calvin-D | 1 |" in table and "| SuSIE | paper | ABC→D | 100 |" in table
    assert f"| {label} | ours | calvin-D | 1 | 3 |" in table and "| Oracle GCBC | paper |" in table
    assert r" & ours & calvin-D" in table


def test_susie_results_render_in_both_tables(tmp_path, capsys):
    """SuSIE's rows (from results.json files as the harness writes them) beside the paper's."""
    from susie_bench.evaluation.rundir import RESULTS_FILE

    base = {"agent": {"name": "susie", "target": "susie_bench.agents.susie:SusieAgent",
                      "kwargs": {"subgoal": "/x/runs/subgoal-cpu/checkpoints/0016000/model", "steps": 20}},
            "complete": True, "instructions": {"set": "eval", "sha256": "0"}, "scene": "D", "env": "calvin-D",
            "versions": {"mujoco": "3"}}
    chained = {**base, "protocol": "chains", "num_chains": 100, "num_chains_scored": 100, "avg_seq_len": 1.5,
               "chain_sr": {"1": 0.8, "2": 0.4, "3": 0.2, "4": 0.1, "5": 0.0}}
    single = {**base, "protocol": "single-task", "tasks": ["move_slider_left", "turn_on_lightbulb", "open_drawer",
                                                          "turn_on_led"], "episodes_per_task": 25, "num_episodes": 100,
              "num_episodes_scored": 100, "ep_len": 144, "average_success_rate": 0.5,
              "success_rates": {"move_slider_left": 0.2, "turn_on_lightbulb": 0.4, "open_drawer": 0.6, "turn_on_led": 0.8}}
    for name, results in (("chains", chained), ("t3", single)):
        (tmp_path / name).mkdir()
        (tmp_path / name / RESULTS_FILE).write_text(json.dumps(results))
    assert cli(["table", str(tmp_path / "chains"), str(tmp_path / "t3")]) == 0
    table = capsys.readouterr().out
    label = "susie (steps=20, subgoal=subgoal-cpu/checkpoints/0016000/model)"
    assert f"| {label} | ours | calvin-D | 100 | 0.80 | 0.40 | 0.20 | 0.10 | 0.00 | 1.50 |" in table
    assert "| SuSIE | paper | ABC→D | 100 | 0.87 |" in table
    assert f"| {label} | ours | calvin-D | 25 | 144 | 0.20 | 0.40 | 0.60 | 0.80 | 0.50 |" in table
    assert "| Oracle GCBC | paper | CALVIN | – | 144 | 0.52 |" in table
    assert rf"{label} & ours & calvin-D & 100 & 0.80" in table and rf"{label} & ours & calvin-D & 25 & 144 & 0.20" in table


def test_the_subgoals_command_draws_all_34_tasks(checkpoints, tmp_path, capsys):
    out = tmp_path / "grid.png"
    assert cli(["subgoals", checkpoints["subgoal"], "--env", "calvin-D", "--out", str(out), "--steps", "2"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    import cv2

    grid = cv2.imread(str(out))
    assert grid.shape[1] == 6 * 192 and grid.shape[0] > 6 * 192  # 35 cells: the start and 34 tasks
    assert cli(["subgoals", str(tmp_path / "nowhere"), "--out", str(out)]) == 2
    assert "no such model directory" in capsys.readouterr().err
    # a WidowX scene: a row per task (scene C has four), its trial 0 and three subgoals
    widowx = tmp_path / "grid_C.png"
    assert cli(["subgoals", checkpoints["subgoal"], "--env", "widowx-C", "--out", str(widowx), "--steps", "2"]) == 0
    grid = cv2.imread(str(widowx))
    assert grid.shape[1] == 4 * 192 and 4 * 192 < grid.shape[0] < 5 * 192


def test_grounding_gives_the_subgoal_model_one_of_its_training_sentences(checkpoints, tmp_path, monkeypatch):
    trained = {"open_drawer": ["open the drawer", "pull the drawer open"], "turn_on_led": ["turn on the led light"]}
    subgoal = SubgoalModel.from_pretrained(checkpoints["subgoal"])
    grounded_dir = subgoal.save_pretrained(tmp_path / "grounded", {"instructions": trained})
    agent = SusieAgent(subgoal=grounded_dir, policy=checkpoints["policy"], grounding="nearest-task")
    given = []
    sample = agent.subgoal_model.sample
    monkeypatch.setattr(agent.subgoal_model, "sample",
                        lambda images, instructions, *a, **k: given.extend(instructions) or sample(images, instructions, *a, **k))
    for instruction in ("pull the drawer open", "switch on the green light", "turn on the led light"):
        agent.reset(instruction)
        agent.act(fake_obs(0))
    sentences = {s for group in trained.values() for s in group}
    assert given[0] == "pull the drawer open" and given[2] == "turn on the led light" and set(given) <= sentences
    raw = SusieAgent(**checkpoints)  # the default hands the instruction over as it is
    assert raw.grounding.sentence("switch on the green light") == "switch on the green light"
    with pytest.raises(CheckpointError, match="no training sentences"):
        SusieAgent(**checkpoints, grounding="nearest-task")
    families = subgoal.save_pretrained(tmp_path / "bridge", {"instructions": {"put_in": ["put the corn in the pot"]}})
    with pytest.raises(ValueError, match="labelled by task family"):
        SusieAgent(subgoal=families, policy=checkpoints["policy"], grounding="nearest-task")
