"""README.md, docs/*.md, CHANGELOG.md, the model cards and the recorded results stay in step with the code.

* every relative link (and image) in README.md, docs/, CHANGELOG.md, the model cards
  (``assets/checkpoints/*.md``) and the Markdown under ``benchmarks/results/`` points to an
  existing file, and a ``#anchor`` to a heading;
* none of those pages, nor any text file under ``benchmarks/results/``, keeps a lab diary
  (work sessions by number) or an absolute path of the machine that wrote it (under the
  file-system root's ``work``, ``root``, ``home``, ``tmp``; see ``MACHINE_DIRS``);
* every ``ycb-grasp <sub>`` / ``yolopose <sub>`` command in a shell code block names a real
  subcommand, and every ``--flag`` on it is an option of that subcommand (checked against the
  argparse parsers the console scripts build);
* every ```` ```python ```` block compiles, and runs: each page's blocks are executed in one
  subprocess, each block in a fresh namespace (so it must import what it uses), in a scratch
  folder where ``assets/`` is the repository's. A block whose cost does not fit a test (training,
  a dataset on disk) carries ``<!-- docs-test: skip (reason) -->`` on the line before it;
* README.md stays short enough to read in five minutes, and links every docs page and CHANGELOG.md.

The checks that parse Markdown are fast; executing the Python blocks takes about half a minute
(they build envs and load the shipped checkpoint).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CHANGELOG = ROOT / "CHANGELOG.md"
DOC_FILES = [README, *sorted((ROOT / "docs").glob("*.md"))]
MODEL_CARDS = sorted((ROOT / "assets" / "checkpoints").glob("*.md"))
RESULTS = ROOT / "benchmarks" / "results"
RESULT_PAGES = sorted(RESULTS.rglob("*.md"))
LINKED_PAGES = [*DOC_FILES, CHANGELOG, *MODEL_CARDS, *RESULT_PAGES]
README_MAX_BYTES = 12_500
SHELL_LANGS = {"", "bash", "sh", "shell", "console"}
PYTHON_LANGS = {"python", "py"}
# ``<!-- docs-test: skip (why) -->`` on the line before a python block: compiled, not executed.
SKIP_MARKER = re.compile(r"<!--\s*docs-test:\s*skip\s*\((?P<reason>[^)]+)\)\s*-->")


@dataclass
class Block:
    lang: str
    start: int  # 1-based line number of the block's first content line
    lines: list[str] = field(default_factory=list)
    skip: str | None = None  # the reason of a docs-test skip marker right before the block


def rel(path: Path) -> str:
    return str(Path(path).resolve().relative_to(ROOT))


def split_markdown(path: Path) -> tuple[list[Block], list[tuple[int, str]]]:
    """Fenced code blocks, and the (line number, text) lines outside them."""
    blocks: list[Block] = []
    prose: list[tuple[int, str]] = []
    fence: str | None = None
    previous = ""  # the last non-blank line outside a block
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        stripped = line.lstrip()
        if fence is None:
            m = re.match(r"(`{3,}|~{3,})\s*([\w+-]*)", stripped)
            if m:
                fence = m.group(1)
                skip = SKIP_MARKER.fullmatch(previous.strip())
                blocks.append(Block(m.group(2).lower(), number + 1, skip=skip and skip.group("reason")))
                previous = ""
            else:
                prose.append((number, line))
                if stripped:
                    previous = line
        elif stripped.startswith(fence) and not stripped[len(fence):].strip():
            fence = None
        else:
            blocks[-1].lines.append(line)
    if fence is not None:
        raise AssertionError(f"{rel(path)}:{blocks[-1].start - 1}: code block is never closed")
    return blocks, prose


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces -> hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading keeps its text
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    _, prose = split_markdown(path)
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose:
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


# ---------------------------------------------------------------- (a) links


LINK_TARGET = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")  # http:, https:, mailto:, ...


def link_errors(path: Path) -> list[str]:
    errors = []
    _, prose = split_markdown(path)
    for number, line in prose:
        text = re.sub(r"`[^`]*`", "", line)  # inline code is not a link
        # only the "](target)" part is matched, so a link whose text wraps onto an earlier line is still checked
        for target in LINK_TARGET.findall(text):
            if EXTERNAL.match(target):
                continue
            file_part, _, anchor = target.partition("#")
            dest = path if not file_part else (path.parent / file_part).resolve()
            where = f"{rel(path)}:{number}: link {target!r}"
            if not dest.exists():
                errors.append(f"{where}: {file_part} does not exist")
                continue
            if ROOT not in dest.parents and dest != ROOT:
                errors.append(f"{where}: points outside the repository")
                continue
            if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                errors.append(f"{where}: no heading with anchor #{anchor} in {rel(dest)}")
    return errors


@pytest.mark.parametrize("path", LINKED_PAGES, ids=rel)
def test_relative_links_resolve(path):
    errors = link_errors(path)
    assert not errors, "broken links:\n" + "\n".join(errors)


def test_readme_links_every_docs_page():
    _, prose = split_markdown(README)
    linked = set()
    for _, line in prose:
        for target in LINK_TARGET.findall(line):
            if not EXTERNAL.match(target) and target.partition("#")[0]:
                linked.add((ROOT / target.partition("#")[0]).resolve())
    missing = [rel(p) for p in [*DOC_FILES[1:], CHANGELOG] if p.resolve() not in linked]
    assert not missing, f"README.md does not link these docs pages: {missing}"


# ---------------------------------------------------------------- (a2) what is, not what happened

# A work session named by its number, or referred to as the current or a past one: the docs
# describe the code as it is; what changed when belongs in CHANGELOG.md, by commit.
DIARY = re.compile(r"\bsessions?[\s_-]*\d+|\b(?:this|that|last|previous|next|earlier|a later) session\b", re.I)
# An absolute path of the machine a record was made on; records use DATA/, RUNS/, $YCB_GRASP_MODELS.
MACHINE_DIRS = ("work", "root", "home", "tmp", "Users")
MACHINE_PATH = re.compile(r"(?<![\w.~$/-])/(?:" + "|".join(MACHINE_DIRS) + r")/")
BINARY_SUFFIXES = {".png", ".jpg", ".jpeg", ".gif", ".zip", ".safetensors", ".pt", ".onnx", ".npz", ".npy"}


def history_errors(path: Path, text: str) -> list[str]:
    errors = []
    for number, line in enumerate(text.splitlines(), start=1):
        for pattern, what in ((DIARY, "diary wording (say what is; history goes to CHANGELOG.md)"),
                              (MACHINE_PATH, "an absolute machine path (use a relative path or DATA/, RUNS/, ...)")):
            m = pattern.search(line)
            if m:
                errors.append(f"{rel(path)}:{number}: {what}: {m.group(0)!r} in {line.strip()[:100]!r}")
    return errors


def result_text_files() -> list[Path]:
    """Every text file under benchmarks/results/ (records, logs, scripts), binaries skipped."""
    out = []
    for path in sorted(RESULTS.rglob("*")):
        if path.is_file() and path.suffix.lower() not in BINARY_SUFFIXES:
            head = path.read_bytes()[:8192]
            if b"\0" not in head:
                out.append(path)
    return out


@pytest.mark.parametrize("path", [*DOC_FILES, CHANGELOG, *MODEL_CARDS], ids=rel)
def test_pages_say_what_is(path):
    errors = history_errors(path, path.read_text(encoding="utf-8"))
    assert not errors, "\n".join(errors)


def test_results_have_no_diary_or_machine_paths():
    errors, checked = [], 0
    for path in result_text_files():
        checked += 1
        errors += history_errors(path, path.read_text(encoding="utf-8", errors="replace"))
    assert checked >= 50, f"only {checked} text files found under {rel(RESULTS)}"
    assert not errors, f"{len(errors)} lines:\n" + "\n".join(errors[:40])


def test_result_file_names_are_plain():
    odd = [rel(p) for p in RESULTS.rglob("*") if re.search(r"[^A-Za-z0-9._-]", p.name)]
    assert not odd, f"file or folder names with characters other than letters, digits, '.', '_', '-': {odd}"


def test_history_checker_catches_diary_and_paths():
    root, tmp, home = (f"/{d}/" for d in ("root", "tmp", "home"))  # built, so a git grep for machine paths skips this file
    word = "session"  # built too: the samples below are the wording the checker refuses
    text = (f"Measured in {word} 7 on this tree.\nRerun (this {word}) beside ok text.\n"
            f"`--data {root}.cache/yolopose/data` and {tmp}x.log\nhttps://example.org{home}x and DATA/x are fine\n"
            f"a training {word} ends at --stop-at\n")
    errors = history_errors(ROOT / "x.md", text)
    assert [e.split(":")[1] for e in errors] == ["1", "2", "3"], errors


# ---------------------------------------------------------------- (b) commands


def parsers() -> dict[str, argparse.ArgumentParser]:
    from ycb_grasp.cli import build_parser as ycb_grasp_parser
    from yolopose.cli import build_parser as yolopose_parser

    return {"ycb-grasp": ycb_grasp_parser(), "yolopose": yolopose_parser()}


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


# ``yolopose``/``ycb-grasp`` as console scripts, or their modules run with ``python -m`` / ``torchrun -m``.
PROGRAMS = {"ycb-grasp": "ycb-grasp", "yolopose": "yolopose"}
MODULES = {"yolopose.cli": "yolopose", "ycb_grasp.cli": "ycb-grasp"}
SEPARATORS = {"&&", "||", "&", ";", "|", "(", ")"}


def logical_lines(block: Block) -> list[tuple[int, str]]:
    """Lines of a shell block with backslash continuations joined, each with its first line number."""
    out: list[tuple[int, str]] = []
    pending: tuple[int, str] | None = None
    for offset, line in enumerate(block.lines):
        number = block.start + offset
        if pending is not None:
            number, line = pending[0], pending[1] + " " + line
        if line.rstrip().endswith("\\"):
            pending = (number, line.rstrip()[:-1])
        else:
            pending = None
            out.append((number, line))
    if pending is not None:
        out.append(pending)
    return out


def shell_commands(line: str) -> list[list[str]]:
    """Words of each simple command on ``line`` (comments dropped, split at ``&&``, ``;``, ``|``, ``&``)."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    commands: list[list[str]] = [[]]
    for token in lexer:
        if token in SEPARATORS or set(token) <= set("&|;()"):
            commands.append([])
        else:
            commands[-1].append(token)
    return [c for c in commands if c]


def command_errors(path: Path, programs: dict[str, argparse.ArgumentParser]) -> tuple[list[str], int]:
    errors, checked = [], 0
    blocks, _ = split_markdown(path)
    subs = {name: subcommands(p) for name, p in programs.items()}
    for block in blocks:
        if block.lang not in SHELL_LANGS:
            continue
        for number, line in logical_lines(block):
            where = f"{rel(path)}:{number}"
            try:
                commands = shell_commands(line)
            except ValueError as err:
                errors.append(f"{where}: cannot split {line.strip()!r}: {err}")
                continue
            for words in commands:
                for i, word in enumerate(words):
                    if word in PROGRAMS and i > 0 and words[i - 1].startswith("--"):
                        continue  # an option's value (`--estimator yolopose`), not the program
                    if word in PROGRAMS:
                        program = PROGRAMS[word]
                    elif word in MODULES and i > 0 and words[i - 1] == "-m":
                        program = MODULES[word]
                    else:
                        continue
                    checked += 1
                    rest = words[i + 1:]
                    if not rest or rest[0] == "...":
                        errors.append(f"{where}: `{word}` without a subcommand")
                        break
                    if rest[0].startswith("-"):  # options of the program itself (--help, --version)
                        parser, args, label = programs[program], rest, program
                    elif rest[0] not in subs[program]:
                        errors.append(f"{where}: `{program} {rest[0]}` is not a subcommand "
                                      f"(known: {sorted(subs[program])})")
                        break
                    else:
                        parser, args, label = subs[program][rest[0]], rest[1:], f"{program} {rest[0]}"
                    known = parser._option_string_actions
                    for arg in args:
                        # Values are not checked, so words with shell variables ($NODE, $HOST, ...)
                        # need no resolving: they are never option names; only option names are.
                        if arg == "--" or not arg.startswith("-") or re.fullmatch(r"-\d.*", arg):
                            continue
                        flag = arg.split("=", 1)[0]
                        if flag not in known:
                            errors.append(f"{where}: `{label}` has no option {flag!r}")
                    break  # one program per simple command
    return errors, checked


def test_commands_name_real_subcommands_and_flags():
    programs = parsers()
    errors, checked = [], 0
    for path in DOC_FILES:
        e, n = command_errors(path, programs)
        errors += e
        checked += n
    assert checked >= 10, f"only {checked} ycb-grasp/yolopose commands found in the docs' shell blocks"
    assert not errors, "commands that disagree with the CLI:\n" + "\n".join(errors)


def test_command_checker_catches_bad_flags_and_subcommands(tmp_path, monkeypatch):
    """The checker itself: a wrong flag and a wrong subcommand are reported with file and line."""
    bad = tmp_path / "bad.md"
    bad.write_text("text\n```bash\nyolopose train --data d --out o \\\n    --no-such-flag 3\n"
                   "MUJOCO_GL=egl ycb-grasp evalu8 --episodes 2 && ycb-grasp evaluate --episodez 2\n```\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)  # rel() names files relative to ROOT
    errors, checked = command_errors(bad, parsers())
    assert checked == 3
    assert any("bad.md:3" in e and "--no-such-flag" in e for e in errors), errors
    assert any("bad.md:5" in e and "evalu8" in e for e in errors), errors
    assert any("bad.md:5" in e and "--episodez" in e for e in errors), errors


# ---------------------------------------------------------------- (c) python blocks


@pytest.mark.parametrize("path", [*DOC_FILES, CHANGELOG, *MODEL_CARDS], ids=rel)
def test_python_blocks_compile(path):
    errors = []
    blocks, _ = split_markdown(path)
    for block in blocks:
        if block.lang not in PYTHON_LANGS:
            continue
        try:
            compile("\n".join(block.lines) + "\n", f"{rel(path)}:{block.start}", "exec")
        except SyntaxError as err:
            errors.append(f"{rel(path)}:{block.start + (err.lineno or 1) - 1}: {err.msg}: {(err.text or '').strip()!r}")
    assert not errors, "python blocks that do not compile:\n" + "\n".join(errors)


# Runs in the subprocess: reads [[where, code], ...] from stdin, executes each block in a fresh
# namespace (envs it leaves open are closed), prints one JSON line per block.
RUNNER = r"""
import gc, json, sys, time, traceback
for where, code in json.load(sys.stdin):
    ns = {"__name__": "__main__"}
    t0 = time.perf_counter()
    try:
        exec(compile(code, where, "exec"), ns)
        result = {"where": where, "ok": True}
    except BaseException as err:
        tb = traceback.extract_tb(err.__traceback__)
        line = next((f.lineno for f in reversed(tb) if f.filename == where), None)
        result = {"where": where, "ok": False, "line": line, "error": f"{type(err).__name__}: {err}",
                  "traceback": "".join(traceback.format_exception(err))[-1500:]}
    result["seconds"] = round(time.perf_counter() - t0, 2)
    for value in list(ns.values()):
        if type(value).__module__.split(".")[0] in ("gymnasium", "ycb_grasp") and hasattr(value, "close"):
            try:
                value.close()
            except Exception:
                pass
    del ns
    gc.collect()
    print("DOCS-BLOCK " + json.dumps(result), flush=True)
"""
BLOCKS_TIMEOUT_S = 240  # per page; all pages together take about half a minute on 2 cores


def runnable_blocks(path: Path) -> list[tuple[str, str]]:
    return [(f"{rel(path)}:{b.start}", "\n".join(b.lines) + "\n")
            for b in split_markdown(path)[0] if b.lang in PYTHON_LANGS and not b.skip]


def run_blocks(blocks: list[tuple[str, str]], cwd: Path) -> list[dict]:
    """Execute the blocks in one fresh interpreter in ``cwd``; one result dict per block."""
    (cwd / "assets").symlink_to(ROOT / "assets", target_is_directory=True)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run([sys.executable, "-c", RUNNER], input=json.dumps(blocks), capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=BLOCKS_TIMEOUT_S)
    results = [json.loads(line[len("DOCS-BLOCK "):]) for line in proc.stdout.splitlines()
               if line.startswith("DOCS-BLOCK ")]
    if len(results) != len(blocks):
        raise AssertionError(f"the block runner stopped after {len(results)} of {len(blocks)} blocks "
                             f"(exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    return results


PAGES_WITH_PYTHON = [p for p in [*DOC_FILES, CHANGELOG, *MODEL_CARDS] if runnable_blocks(p)]


@pytest.mark.parametrize("path", PAGES_WITH_PYTHON, ids=rel)
def test_python_blocks_run(path, tmp_path, ycb_root):
    results = run_blocks(runnable_blocks(path), tmp_path)
    failed = [r for r in results if not r["ok"]]
    report = "\n\n".join(f"{r['where']} (block line {r['line']}, {r['seconds']} s): {r['error']}\n{r['traceback']}"
                         for r in failed)
    assert not failed, f"python blocks that fail when run (mark an expensive one with " \
                       f"<!-- docs-test: skip (reason) -->):\n{report}"


def test_skip_marker_and_block_runner(tmp_path):
    """The marker is read from the line before a block; the runner reports each block on its own."""
    page = tmp_path / "page.md"
    page.write_text("text\n\n<!-- docs-test: skip (trains for an hour) -->\n```python\ntrain()\n```\n\n"
                    "```python\nimport math\nx = math.sqrt(4)\n```\n\n```python\nprint(x)\n```\n")
    blocks = [b for b in split_markdown(page)[0]]
    assert [b.skip for b in blocks] == ["trains for an hour", None, None]
    run = [(f"page.md:{b.start}", "\n".join(b.lines) + "\n") for b in blocks if not b.skip]
    (tmp_path / "cwd").mkdir()
    results = run_blocks(run, tmp_path / "cwd")
    assert [r["ok"] for r in results] == [True, False]
    assert results[1]["error"].startswith("NameError") and results[1]["line"] == 1  # fresh namespace per block


# ---------------------------------------------------------------- (d) README size


def test_readme_is_short():
    size = README.stat().st_size
    assert size <= README_MAX_BYTES, (f"README.md is {size} bytes (limit {README_MAX_BYTES}): move detail into "
                                      "docs/ and link it")
