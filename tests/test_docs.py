"""README.md and docs/*.md stay in step with the code.

* every relative link (and image) points to an existing file, and a ``#anchor`` to a heading;
* every ``ycb-grasp <sub>`` / ``yolopose <sub>`` command in a shell code block names a real
  subcommand, and every ``--flag`` on it is an option of that subcommand (checked against the
  argparse parsers the console scripts build);
* every ```` ```python ```` block compiles;
* README.md stays short enough to read in five minutes, and links every docs page.

Fast: parses Markdown and builds the two argparse parsers; no training, no rendering.
"""

from __future__ import annotations

import argparse
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOC_FILES = [README, *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_BYTES = 12_500
SHELL_LANGS = {"", "bash", "sh", "shell", "console"}
PYTHON_LANGS = {"python", "py"}


@dataclass
class Block:
    lang: str
    start: int  # 1-based line number of the block's first content line
    lines: list[str] = field(default_factory=list)


def rel(path: Path) -> str:
    return str(Path(path).resolve().relative_to(ROOT))


def split_markdown(path: Path) -> tuple[list[Block], list[tuple[int, str]]]:
    """Fenced code blocks, and the (line number, text) lines outside them."""
    blocks: list[Block] = []
    prose: list[tuple[int, str]] = []
    fence: str | None = None
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        stripped = line.lstrip()
        if fence is None:
            m = re.match(r"(`{3,}|~{3,})\s*([\w+-]*)", stripped)
            if m:
                fence = m.group(1)
                blocks.append(Block(m.group(2).lower(), number + 1))
            else:
                prose.append((number, line))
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


@pytest.mark.parametrize("path", DOC_FILES, ids=rel)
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
    missing = [rel(p) for p in DOC_FILES[1:] if p.resolve() not in linked]
    assert not missing, f"README.md does not link these docs pages: {missing}"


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


@pytest.mark.parametrize("path", DOC_FILES, ids=rel)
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


# ---------------------------------------------------------------- (d) README size


def test_readme_is_short():
    size = README.stat().st_size
    assert size <= README_MAX_BYTES, (f"README.md is {size} bytes (limit {README_MAX_BYTES}): move detail into "
                                      "docs/ and link it")
