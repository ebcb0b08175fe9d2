"""The README and the pages in docs/ say what the code does.

Every fenced code block in ``README.md`` and ``docs/**/*.md`` is one of:

- ``python``: executed, each block alone, in a subprocess in a fresh directory (so it must be
  self-contained: a user pastes it as it is);
- ``bash``: every command in it is checked. ``susie-bench ...`` is parsed by the real argparse
  parser (``susie_bench.cli.build_parser``) without being run, so a renamed subcommand, flag or
  choice fails here; ``accelerate launch`` / ``torchrun -m susie_bench.training.*`` are parsed as
  the ``susie-bench train`` command they equal; ``python benchmarks/X.py`` and ``python docs/X.py``
  must name an existing script (and, in a slow test, every ``--flag`` must be in its ``--help``);
  other programs must be ones we know (pip, lerobot's, git, ...);
- ``toml``: parsed;
- ``text`` or ``mermaid``: output, layouts and diagrams, not meant to be pasted; not checked.

A block without a language fails: say which kind it is. The synopsis conventions in bash blocks
are understood: ``[--opt VALUE]`` (optional, checked as if given), ``a|b`` (checked as ``a``),
a capitalised placeholder (``NAME``, ``DIR``, ``K``) for any value, and ``...`` for "the rest of
the command" (then missing required options are not an error). A python block that needs data
or a server says so in an HTML comment on the line above its fence,
``<!-- docs-test: needs calvin-data -->`` (or ``bridge-data``, ``policy-server``); those run in
the slow suite (``python -m pytest -m slow``).

The README's own claims are checked too: its two set-up commands are the ones ``.ci/run`` runs,
its leaderboard rows are the leaderboard's, its links resolve, and it stays a front door
(at most 200 lines). Every ``susie_bench.x.y`` named in the pages imports, every repository path
named exists, and every ``susie_bench/...-v0`` id is registered.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import shlex
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]
CI_SCRIPT = ROOT / ".ci" / "run"
LEADERBOARD_README = ROOT / "leaderboard" / "README.md"

PYTHON_LANGS = {"python", "py"}
SHELL_LANGS = {"bash", "sh", "shell"}
TOML_LANGS = {"toml"}
INERT_LANGS = {"text", "mermaid"}  # output, layouts, diagrams: not meant to be pasted
NEEDS = {"calvin-data", "bridge-data", "policy-server"}
PYTHON_TIMEOUT_S = 180

# Programs a shell block may call besides ours, unchecked: the package managers, LeRobot's tools
# (in their own venv), openpi's server, git, the docs' own builder.
EXTERNAL_PROGRAMS = {"pip", "pip3", "git", "mkdocs", "uv", "lerobot-doctor", "lerobot-train",
                     "lerobot-dataset-viz", "."}
TRAINING_MODULES = {
    # python -m MODULE ARGS is `susie-bench train PREFIX ARGS` (the modules' __main__ blocks build the
    # same arguments as the CLI's train subcommands).
    "susie_bench.training.policy": [],       # ARGS start with the policy kind
    "susie_bench.training.subgoal": ["subgoal"],
    "susie_bench.training.unipi": [],        # ARGS start with video or inverse-dynamics
}
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*$")


@dataclass(frozen=True)
class Block:
    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    needs: frozenset[str]

    @property
    def id(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^`\s]*)[^`]*$")
NEEDS_COMMENT = re.compile(r"<!--\s*docs-test:\s*needs\s+(?P<needs>[\w\s,-]+?)\s*-->")


def parse_blocks(path: Path) -> list[Block]:
    lines = path.read_text().splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, fence, lang = len(m["indent"]), m["fence"], m["info"].lower()
        needs: frozenset[str] = frozenset()
        if i > 0 and (c := NEEDS_COMMENT.search(lines[i - 1])):
            needs = frozenset(n for n in re.split(r"[\s,]+", c["needs"]) if n)
        body = []
        j = i + 1
        while j < len(lines):
            stripped = lines[j].strip()
            if stripped.startswith(fence[0] * len(fence)) and set(stripped) == {fence[0]}:
                break
            body.append(lines[j][indent:] if lines[j][:indent].strip() == "" else lines[j])
            j += 1
        else:
            raise AssertionError(f"{path}:{i + 1}: code block never closed")
        blocks.append(Block(path, i + 1, lang, "\n".join(body) + "\n", needs))
        i = j + 1
    return blocks


BLOCKS = [block for page in PAGES for block in parse_blocks(page)]


def blocks_of(langs: set[str]) -> list[Block]:
    return [b for b in BLOCKS if b.lang in langs]


def test_pages_have_blocks_and_every_block_says_what_it_is():
    assert len(PAGES) > 10 and len(BLOCKS) > 40
    known = PYTHON_LANGS | SHELL_LANGS | TOML_LANGS | INERT_LANGS
    unmarked = [b.id for b in BLOCKS if b.lang not in known]
    assert not unmarked, f"code blocks without a known language (mark output or layouts ```text): {unmarked}"
    bad_needs = [(b.id, sorted(b.needs - NEEDS)) for b in BLOCKS if b.needs - NEEDS]
    assert not bad_needs, bad_needs
    assert not [b.id for b in BLOCKS if b.needs and b.lang not in PYTHON_LANGS]


# ---------------------------------------------------------------- python blocks, executed


def run_python(block: Block, cwd: Path) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    env.setdefault("OMP_NUM_THREADS", "1")
    proc = subprocess.run([sys.executable, "-c", block.code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=PYTHON_TIMEOUT_S, check=False)
    assert proc.returncode == 0, f"{block.id} failed:\n{block.code}\n--- stderr:\n{proc.stderr[-4000:]}"


FAST_PYTHON = [b for b in blocks_of(PYTHON_LANGS) if not b.needs]
SLOW_PYTHON = [b for b in blocks_of(PYTHON_LANGS) if b.needs]


@pytest.mark.parametrize("block", FAST_PYTHON, ids=[b.id for b in FAST_PYTHON])
def test_python_block_runs(block, tmp_path):
    run_python(block, tmp_path)


def _cli(cwd: Path, *args: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "susie_bench.cli", *args, "--no-progress"], cwd=cwd,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]


@pytest.fixture(scope="module")
def calvin_data(tmp_path_factory):
    """A tiny CALVIN-D collection at ./data/D, every completed task labelled."""
    root = tmp_path_factory.mktemp("calvin-data")
    _cli(root, "collect", "--env", "calvin-D", "--frames", "150", "--episode-len", "50", "--coverage", "1",
         "--out", "data/D")
    return root


@pytest.fixture(scope="module")
def bridge_data(tmp_path_factory):
    """Two bridge-like demonstrations at ./data/bridge and two clips at ./data/video, 64 px."""
    root = tmp_path_factory.mktemp("bridge-data")
    for env, out in (("bridge-like", "data/bridge"), ("video", "data/video")):
        _cli(root, "collect", "--env", env, "--trajectories", "2", "--image-size", "64", "--out", out)
    return root


@pytest.fixture(scope="module")
def policy_server(tmp_path_factory):
    """``susie-bench serve --agent random`` on 127.0.0.1:8000, the address the pages' examples use."""
    with socket.socket() as s:
        if s.connect_ex(("127.0.0.1", 8000)) == 0:
            pytest.skip("port 8000 is taken on this machine")
    root = tmp_path_factory.mktemp("policy-server")
    server = subprocess.Popen([sys.executable, "-m", "susie_bench.cli", "serve", "--agent", "random", "--port", "8000"],
                              cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen("http://127.0.0.1:8000/healthz", timeout=2):
                    break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, "the server did not come up"
                time.sleep(0.3)
        yield root
    finally:
        server.terminate()
        server.wait(timeout=30)


@pytest.mark.slow
@pytest.mark.parametrize("block", SLOW_PYTHON, ids=[b.id for b in SLOW_PYTHON])
def test_python_block_with_data_runs(block, request):
    cwd = None
    for need in sorted(block.needs):
        cwd = request.getfixturevalue(need.replace("-", "_"))
    run_python(block, cwd)


# ---------------------------------------------------------------- shell blocks, parsed


def shell_commands(code: str) -> list[list[str]]:
    """The commands of a shell block: continuation lines joined, comments dropped, split at
    ``&&``, ``||``, ``;`` and ``|``."""
    commands = []
    for line in code.replace("\\\n", " ").splitlines():
        lexer = shlex.shlex(line, posix=True, punctuation_chars=False)
        lexer.whitespace_split, lexer.commenters = True, "#"
        current: list[str] = []
        for token in lexer:
            if token in ("&&", "||", ";", "|"):
                commands.append(current)
                current = []
            else:
                current.append(token)
        commands.append(current)
    return [c for c in commands if c]


def desynopsise(tokens: list[str]) -> tuple[list[str], bool]:
    """``[--a 1]`` -> ``--a 1``, ``x|y`` -> ``x``, drop ``...``; returns (args, partial)."""
    out, depth, partial = [], 0, False
    for token in tokens:
        if token == "...":
            partial = True
            continue
        while token.startswith("["):
            token, depth = token[1:], depth + 1
        while token.endswith("]") and depth > 0 and token.count("]") > token.count("["):
            token, depth = token[:-1], depth - 1
        if token.endswith("..."):  # TASK,... : a list of values
            token, partial = token[:-3].rstrip(",") or token, True
        if "|" in token:
            token = token.split("|")[0]
        if token:
            out.append(token)
    return out, partial


class _Placeholders:
    """``choices`` that also admit placeholders."""

    def __init__(self, choices):
        self.choices = choices

    def __contains__(self, value):
        return (isinstance(value, str) and bool(PLACEHOLDER.match(value))) or value in self.choices

    def __iter__(self):
        return iter(self.choices)


def _relax(parser: argparse.ArgumentParser, partial: bool) -> None:
    parser.allow_abbrev = False  # the pages spell every flag out: --frame must not pass for --frames
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _relax(sub, partial)
            continue
        if callable(action.type):
            original = action.type

            def typed(text, original=original):
                return text if PLACEHOLDER.match(text) else original(text)

            typed.__name__ = getattr(original, "__name__", "type")
            action.type = typed
        if action.choices is not None:
            action.choices = _Placeholders(action.choices)
        if partial:
            action.required = False


def parse_cli(args: list[str], partial: bool) -> None:
    from susie_bench.cli import build_parser

    parser = build_parser()  # a fresh one: _relax changes it
    _relax(parser, partial)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(args)
    except SystemExit as e:
        if e.code == 0:  # -h
            return
        if re.search(r"invalid choice: '[A-Z][A-Z0-9_]*'", err.getvalue()):
            return  # a placeholder subcommand (`susie-bench train KIND ...`): subparsers cannot be relaxed
        raise AssertionError(f"susie-bench {shlex.join(args)}: {err.getvalue().strip()}") from e


def check_command(tokens: list[str], scripts: list[tuple[Path, list[str]]]) -> None:
    program, *args = tokens
    args, partial = desynopsise(args)
    if program == "susie-bench":
        parse_cli(args, partial)
        return
    if program in ("accelerate", "torchrun"):
        assert "-m" in args, f"{program} without -m: {tokens}"
        module, rest = args[args.index("-m") + 1], args[args.index("-m") + 2:]
        assert module in TRAINING_MODULES, f"{program} runs {module}, which no check knows"
        parse_cli(["train", *TRAINING_MODULES[module], *rest], partial)
        return
    if program in ("python", "python3"):
        if args[:2] == ["-m", "pytest"]:
            for arg in args[2:]:
                if arg.startswith("tests/"):
                    assert (ROOT / arg.split("::")[0]).exists(), f"no {arg}"
            return
        if args[:2] == ["-m", "venv"]:
            return
        if args[:1] == ["-m"] and args[1] in TRAINING_MODULES:
            parse_cli(["train", *TRAINING_MODULES[args[1]], *args[2:]], partial)
            return
        script = ROOT / args[0]
        assert args[0].startswith(("benchmarks/", "scripts/")) and script.is_file(), f"no script {args[0]}"
        scripts.append((script, args[1:]))
        return
    if program in EXTERNAL_PROGRAMS or program.endswith("/bin/pip"):
        return
    raise AssertionError(f"a command the docs test does not know: {shlex.join(tokens)} (add a check)")


SHELL_BLOCKS = blocks_of(SHELL_LANGS)


@pytest.mark.parametrize("block", SHELL_BLOCKS, ids=[b.id for b in SHELL_BLOCKS])
def test_shell_block_commands_parse(block):
    commands = shell_commands(block.code)
    assert commands, f"{block.id}: an empty shell block"
    for tokens in commands:
        check_command(tokens, [])


def test_the_cli_check_catches_renamed_flags():
    parse_cli(["run", "--agent", "random", "--env", "calvin-D", "--num-chains", "10", "--out", "x"], False)
    for bad in (["run", "--agent", "random", "--env", "calvin-D", "--chains", "10", "--out", "x"],
                ["run", "--agent", "random", "--env", "calvin-D", "--backend", "dask", "--out", "x"],
                ["runs", "--agent", "random"],
                ["train", "lcbc", "--data", "d", "--out", "o", "--config", "huge"],
                ["run", "--agent", "random", "--env", "calvin-D", "--out", "x", "--video", "many"],
                ["collect", "--env", "calvin-D", "--frame", "10", "--out", "x"]):
        with pytest.raises(AssertionError):
            parse_cli(bad, False)
    synopsis = "[--workers 2] [--backend local|ray [--address ADDR]] ... --agent-kwarg sizes=[1,2]"
    args, partial = desynopsise(shlex.split(synopsis))
    assert args == ["--workers", "2", "--backend", "local", "--address", "ADDR", "--agent-kwarg", "sizes=[1,2]"]
    assert partial


def _prose_commands() -> list[tuple[Path, list[str]]]:
    """Commands quoted in the prose (`` `susie-bench run ... --resume` ``, `` `python benchmarks/X.py --flag` ``)."""
    out = []
    for page, span in _code_spans():
        if span.strip().startswith(("susie-bench ", "python benchmarks/", "python docs/")):
            out.extend((page, tokens) for tokens in shell_commands(span))
    return out


def test_prose_commands_parse():
    """Commands quoted in running text are checked as the blocks' are (always as fragments: prose
    leaves out what the sentence is not about)."""
    commands = [(page, tokens) for page, tokens in _prose_commands() if tokens[0] == "susie-bench"]
    assert len(commands) > 30
    for page, tokens in commands:
        args, _ = desynopsise(tokens[1:])
        try:
            parse_cli(args, partial=True)
        except AssertionError as e:
            raise AssertionError(f"{page.relative_to(ROOT)}: {e}") from None


def _script_flags() -> list[tuple[Path, list[str]]]:
    scripts: list[tuple[Path, list[str]]] = []
    commands = [tokens for block in SHELL_BLOCKS for tokens in shell_commands(block.code)]
    commands += [tokens for _, tokens in _prose_commands()]
    for tokens in commands:
        if tokens[0] in ("python", "python3") and tokens[1:2] != ["-m"]:
            check_command(tokens, scripts)
    return scripts


@pytest.mark.slow
def test_benchmark_script_flags_exist():
    """Each ``--flag`` a page passes to a benchmark or render script appears in that script's --help."""
    scripts: dict[Path, set[str]] = {}
    assert len(_script_flags()) > 20
    for script, args in _script_flags():
        scripts.setdefault(script, set()).update(a.split("=")[0] for a in desynopsise(args)[0] if a.startswith("--"))
    for script, flags in scripts.items():
        proc = subprocess.run([sys.executable, str(script), "--help"], cwd=ROOT, capture_output=True, text=True,
                              timeout=300, check=False)
        assert proc.returncode == 0, f"{script} --help: {proc.stderr[-2000:]}"
        missing = sorted(f for f in flags if f not in proc.stdout)
        assert not missing, f"{script.relative_to(ROOT)} has no {missing}"


@pytest.mark.parametrize("block", blocks_of(TOML_LANGS), ids=[b.id for b in blocks_of(TOML_LANGS)])
def test_toml_block_parses(block):
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    tomllib.loads(block.code)


# ---------------------------------------------------------------- the README's claims


def _ci_commands() -> list[str]:
    lines = [line.split("  #")[0].strip() for line in CI_SCRIPT.read_text().splitlines()]
    commands = [line for line in lines if line and not line.startswith("#")]
    return [" ".join(t for t in shlex.split(line) if t != "--quiet") for line in commands]


def test_readme_setup_commands_are_the_ones_ci_runs():
    """``.ci/run`` installs exactly as the README does and runs the README's test command."""
    ci = _ci_commands()
    ci_installs = [c for c in ci if c.startswith("pip install")]
    readme_shell = [b for b in parse_blocks(README) if b.lang in SHELL_LANGS]
    install = next(b for b in readme_shell if b.code.lstrip().startswith("pip install"))
    commands = [" ".join(c) for c in shell_commands(install.code)]
    assert commands[:len(ci_installs)] == ci_installs, (commands, ci_installs)
    assert commands[len(ci_installs)].startswith("susie-bench run ")  # then the main job
    assert ci[-1] == "python -m pytest"
    assert any(b.code.strip() == ci[-1] for b in readme_shell), "the README's test command is not .ci/run's"
    assert any(c.startswith("mkdocs build --strict") for c in ci), ".ci/run does not build the docs"
    copies = [b for b in blocks_of(SHELL_LANGS) if b.code.lstrip().startswith("pip install -c constraints/cpu.txt")]
    assert [b.id for b in copies if b.code != install.code] == [], "the pages' copies of the install command differ"


def test_readme_leaderboard_rows_are_the_leaderboards():
    readme = README.read_text()
    section = readme[readme.index("## Leaderboard"):]
    section = section[:section.index("\n## ", 1)]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) >= 20
    leaderboard = set(LEADERBOARD_README.read_text().splitlines())
    assert [r for r in rows if r not in leaderboard] == []
    assert any(r.startswith("| *paper: SuSIE") for r in rows)


def test_readme_links_resolve_and_it_stays_short():
    text = README.read_text()
    assert len(text.splitlines()) <= 200, "README.md is the front door: move the details into docs/"
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    assert targets
    for target in targets:
        if not re.match(r"^[a-z]+://", target):
            assert (ROOT / target.split("#")[0]).exists(), f"README links to missing {target}"


def test_readme_bring_your_own_agent_runs(tmp_path):
    """The README's five-line agent, saved as my_module.py, through the README's own command."""
    readme = parse_blocks(README)
    agent = next(b for b in readme if b.lang in PYTHON_LANGS and "class StayStill" in b.code)
    (tmp_path / "my_module.py").write_text(agent.code)
    command = next(c for b in readme if b.lang in SHELL_LANGS for c in shell_commands(b.code)
                   if "my_module:StayStill" in c)
    assert command[:2] == ["susie-bench", "run"]
    _cli(tmp_path, *command[1:])
    results = json.loads((tmp_path / command[command.index("--out") + 1] / "results.json").read_text())
    assert results["complete"] and results["num_chains"] == int(command[command.index("--num-chains") + 1])


# ---------------------------------------------------------------- what the pages name


def _prose(path: Path) -> str:
    lines = path.read_text().splitlines()
    fenced = {n for b in parse_blocks(path) for n in range(b.line - 1, b.line + b.code.count("\n") + 1)}
    return "\n".join(line for n, line in enumerate(lines) if n not in fenced)


def _code_spans() -> list[tuple[Path, str]]:
    return [(page, span) for page in PAGES for span in re.findall(r"`([^`]+)`", _prose(page))]


def test_named_modules_and_objects_exist():
    names = sorted({name for _, span in _code_spans()
                    for name in re.findall(r"(?<![\w/.])susie_bench(?:\.[A-Za-z_]\w*)+", span)})
    assert len(names) > 30
    script = """
import importlib, json, sys, warnings
warnings.simplefilter("ignore")
missing = []
for name in json.loads(sys.argv[1]):
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:n]))
        except ModuleNotFoundError:
            continue
        try:
            for attr in parts[n:]:
                obj = getattr(obj, attr)
        except AttributeError:
            missing.append(name)
        break
    else:
        missing.append(name)
print(json.dumps(missing))
"""
    proc = subprocess.run([sys.executable, "-c", script, json.dumps(names)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert json.loads(proc.stdout.splitlines()[-1]) == [], "the docs name objects that do not exist"


REPO_PATH = r"(?<![\w/.\"-])((?:susie_bench|benchmarks|tests|docs|constraints|leaderboard)/[\w./{},*-]*)"


def test_named_paths_exist():
    paths = set()
    for _, span in _code_spans():
        for path in re.findall(REPO_PATH, span):
            if not re.search(r"-v\d+$", path) and not any(s in path for s in ("...", "NAME", "XXXX", "{", "*")):
                paths.add(path.rstrip("."))
    assert len(paths) > 20
    assert sorted(p for p in paths if not (ROOT / p).exists()) == []


def test_named_env_ids_are_registered():
    import gymnasium as gym

    import susie_bench  # noqa: F401  (registers the ids)

    ids = {i for _, span in _code_spans() for i in re.findall(r"susie_bench/\w+-v\d+", span)}
    assert len(ids) >= 6
    assert sorted(i for i in ids if i not in gym.registry) == []
