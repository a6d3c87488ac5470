"""The commands README.md and docs/*.md give a user, read out of the markdown (tests/cli/test_documented_commands.py).

What counts as a command:
- in a fenced block labelled bash/sh/shell/console or unlabelled, or an indented code block: every line
  (joined over trailing backslashes and over a quote left open, a `#` comment dropped, `a && b` split in two)
  whose first word, after any VAR=value assignments, is one of COMMAND_WORDS. A line with non-ASCII text is
  printed output, not a command (e.g. docs/BACKBONES.md's "ulrzoo bench · torch ..." table);
- in running text: an inline code span starting (after any VAR=value) with `ulrzoo` or `python -m ulrzoo` that
  has arguments. Bare names (`ulrzoo privacy`) and synopses (`ulrzoo SUB --help`, `ulrzoo predict|eval|export`,
  anything with `...`) name commands rather than give one, and are left out.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

# The user property under which the documented-commands test leaves each command's time (tests/conftest.py prints it).
TIME_TABLE = "documented_commands_time"
COMMAND_WORDS = ("ulrzoo", "python", "pip", "pytest", "ruff", "vllm", "ollama")
SHELL_LANGS = ("", "bash", "sh", "shell", "console")
_FENCE = re.compile(r"^\s*```\s*([\w+-]*)")
_ASSIGN = re.compile(r"^[A-Z_][A-Z0-9_]*=\S*$")


@dataclass(frozen=True)
class DocCommand:
    file: str            # relative to the repository root
    line: int            # the command's first line
    text: str            # as written, comments dropped, whitespace collapsed
    words: tuple[str, ...] = field(compare=False)   # shlex-split

    @property
    def id(self) -> str:
        return f"{self.file}:{self.line}"


def _strip_comment(line: str) -> str:
    """`line` without a shell comment (a # at the start or after a blank, outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def _is_command(words: list[str]) -> bool:
    rest = list(words)
    while rest and _ASSIGN.match(rest[0]):
        rest.pop(0)
    return bool(rest) and rest[0] in COMMAND_WORDS


def _split_and(words: list[str]) -> list[list[str]]:
    parts, cur = [], []
    for w in words:
        if w == "&&":
            parts.append(cur)
            cur = []
        else:
            cur.append(w)
    return [p for p in parts + [cur] if p]


def _block_commands(lines: list[tuple[int, str]], lang: str) -> list[tuple[int, list[str]]]:
    out, buf, start, open_quote = [], "", 0, False
    for number, raw in lines:
        line = raw[2:] if lang == "console" and raw.startswith("$ ") else raw
        if not buf:
            start = number
        if not open_quote:   # a # inside a quoted python -c "..." program is not a comment
            line = _strip_comment(line)
        buf = f"{buf}\n{line}" if open_quote else buf + line
        if buf.rstrip().endswith("\\"):
            buf = buf.rstrip()[:-1] + " "
            continue
        try:
            words = shlex.split(buf)
            open_quote = False
        except ValueError:   # an open quote: the command goes on (python -c "...")
            open_quote = True
            continue
        text, buf = buf, ""
        if not text.isascii():
            continue
        for part in _split_and(words):
            if _is_command(part):
                out.append((start, part))
    return out


def _is_inline_command(span: str) -> bool:
    words = span.split()
    while words and _ASSIGN.match(words[0]):   # OMP_NUM_THREADS=N ulrzoo ...
        words = words[1:]
    head = 3 if words[:3] == ["python", "-m", "ulrzoo"] else 1 if words[:1] == ["ulrzoo"] else 0
    if not head or "..." in span or not span.isascii():
        return False
    rest = words[head:]
    if not rest:
        return False
    sub = rest[0]
    if "|" in sub or (sub.isupper() and sub.isalpha()):   # ulrzoo predict|eval|export, ulrzoo SUB --help
        return False
    # a bare name: `ulrzoo privacy`, `ulrzoo nav evaluate`
    return not all(re.fullmatch(r"[a-z_]+", w) for w in rest)


def _text_without_fences(text: str) -> str:
    out, inside = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            inside = not inside
            out.append("")
        else:
            out.append("" if inside else line)
    return "\n".join(out)


def commands_in(path: Path, root: Path) -> list[DocCommand]:
    rel = path.relative_to(root).as_posix()
    text = path.read_text(encoding="utf-8")
    found: list[DocCommand] = []
    block: list[tuple[int, str]] | None = None
    lang = ""
    indented: list[tuple[int, str]] = []   # a markdown indented code block (4 spaces, after a blank line)
    prev_blank = True
    for number, line in enumerate(text.splitlines(), 1):
        fence = _FENCE.match(line)
        if block is None and not fence and (indented or prev_blank) and line.startswith("    ") and line.strip():
            indented.append((number, line[4:]))
            continue
        if indented:
            found += [DocCommand(rel, n, shlex.join(words), tuple(words)) for n, words in _block_commands(indented, "")]
            indented = []
        prev_blank = not line.strip()
        if fence and block is None:
            block, lang = [], fence.group(1).lower()
        elif fence:
            if lang in SHELL_LANGS:
                found += [DocCommand(rel, n, shlex.join(words), tuple(words))
                          for n, words in _block_commands(block, lang)]
            block = None
        elif block is not None:
            block.append((number, line))
    plain = _text_without_fences(text)
    for m in re.finditer(r"(?<!`)`([^`]+)`(?!`)", plain):
        span = re.sub(r"\s+", " ", m.group(1)).strip()
        if _is_inline_command(span):
            words = shlex.split(span)
            found.append(DocCommand(rel, plain.count("\n", 0, m.start()) + 1, shlex.join(words), tuple(words)))
    return sorted(found, key=lambda c: c.line)


def documented_commands(root: Path) -> list[DocCommand]:
    """Every command of README.md and docs/*.md, in reading order."""
    files = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    return [c for f in files for c in commands_in(f, root)]
