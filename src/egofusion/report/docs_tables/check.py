"""Rendering the pages, checking them against the files, rewriting them, and the command line
(``python -m egofusion.report.docs_tables --write|--check``)."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from egofusion.report.docs_tables.pages import BLOCKS, PAGES
from egofusion.report.docs_tables.quotes import QUOTES
from egofusion.report.docs_tables.results import COMMAND, REPO, RESULTS

BLOCK_RE = re.compile(
    r"<!-- generated: (?P<name>[\w:.-]+)(?P<note>[^>]*?)-->(?P<body>.*?)<!-- end generated -->",
    re.DOTALL,
)


@dataclass(frozen=True)
class Mismatch:
    """A page that differs from what its files give."""

    page: Path
    block: str
    line: int  # 1 = the block's first line (0: the block is missing, or a quote)
    expected: str
    found: str

    def __str__(self) -> str:
        if self.line == 0:
            return f"{self.page}: {self.block}: {self.expected}"
        return (
            f"{self.page}: block {self.block!r}, line {self.line} differs:\n"
            f"  page:  {self.found!r}\n  files: {self.expected!r}\n"
            f"Run `{COMMAND}` to rewrite it."
        )


def _render_block(root: Path, page: Path, name: str, body: str) -> str:
    """The block's new body; inline blocks (no newline in the page) stay on one line."""
    text = BLOCKS[(page, name)](root, page)
    return f" {text} " if "\n" not in body else f"\n{text}\n"


def render_page(root: Path, page: Path) -> tuple[str, str, list[str]]:
    """``(old text, new text, block names found)`` of one page."""
    old = (root / page).read_text(encoding="utf-8")
    found: list[str] = []

    def replace(m: re.Match[str]) -> str:
        name = m.group("name")
        if (page, name) not in BLOCKS:
            raise KeyError(f"{page}: block {name!r} has no generator in docs_tables.BLOCKS")
        found.append(name)
        body = _render_block(root, page, name, m.group("body"))
        return f"<!-- generated: {name}{m.group('note')}-->{body}<!-- end generated -->"

    return old, BLOCK_RE.sub(replace, old), found


def _expected_blocks(root: Path, page: Path) -> list[str]:
    """The blocks of ``page`` that must be present: all but studies not published yet."""
    out = []
    for p, name in BLOCKS:
        if p != page:
            continue
        if name.startswith("study:") and not (root / RESULTS / name[6:]).is_dir():
            continue
        out.append(name)
    return out


def _first_difference(page: Path, old: str, new: str) -> Mismatch:
    blocks = {m.start(): m.group("name") for m in BLOCK_RE.finditer(old)}
    old_lines, new_lines = old.splitlines(), new.splitlines()
    for i, (a, b) in enumerate(zip(old_lines, new_lines, strict=False)):
        if a != b:
            offset = sum(len(line) + 1 for line in old_lines[:i])
            starts = [s for s in blocks if s <= offset]
            name = blocks[max(starts)] if starts else "?"
            begin = old[: max(starts)].count("\n") if starts else 0
            return Mismatch(page, name, max(1, i - begin), b, a)
    n = min(len(old_lines), len(new_lines))
    return Mismatch(
        page, "?", n + 1, "\n".join(new_lines[n : n + 1]), "\n".join(old_lines[n : n + 1])
    )


def check(root: Path = REPO) -> list[Mismatch]:
    """Every page's blocks and quoted figures against the files; empty when all match."""
    problems: list[Mismatch] = []
    for page in PAGES:
        old, new, found = render_page(root, page)
        for name in _expected_blocks(root, page):
            if name not in found:
                why = f"no `<!-- generated: {name} -->` block in the page"
                if name.startswith("study:"):
                    why = (
                        f"{RESULTS / name[6:]}/ is published but the page has no "
                        f"`<!-- generated: {name} -->` block: add one (and `<!-- end generated "
                        f"-->`) to its section, then run `{COMMAND}`"
                    )
                problems.append(Mismatch(page, name, 0, why, ""))
        if old != new:
            problems.append(_first_difference(page, old, new))
    for q in QUOTES:
        text = " ".join((root / q.page).read_text(encoding="utf-8").split())
        figure = " ".join(q.figure.split())
        try:
            expected = q.value(root)
        except (OSError, KeyError, ValueError, StopIteration, AttributeError) as err:
            expected = f"(unreadable: {type(err).__name__}: {err})"
        if figure not in text:
            why = f"{q.figure!r} ({q.source}) is no longer in the page; update docs_tables.QUOTES"
            problems.append(Mismatch(q.page, "quote", 0, why, ""))
        elif expected != figure:
            why = f"the page says {q.figure!r}, {q.source} gives {expected!r}"
            problems.append(Mismatch(q.page, "quote", 0, why, ""))
    return problems


def write(root: Path = REPO) -> list[Path]:
    """Rewrite every page's blocks from the files; returns the pages that changed."""
    changed = []
    for page in PAGES:
        old, new, _ = render_page(root, page)
        if new != old:
            (root / page).write_text(new, encoding="utf-8")
            changed.append(page)
    return changed


def main(argv: Sequence[str] | None = None) -> int:
    from egofusion.report import docs_tables  # the package's docstring says what it does

    parser = argparse.ArgumentParser(
        prog="python -m egofusion.report.docs_tables",
        description=docs_tables.__doc__.splitlines()[0],
    )
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="rewrite the generated blocks")
    mode.add_argument("--check", action="store_true", help="fail where a page is out of date")
    parser.add_argument(
        "--root", type=Path, default=REPO, help="the repository (default: this one)"
    )
    args = parser.parse_args(argv)
    if args.write:
        for page in write(args.root):
            print(f"rewrote {page}")
        problems = [p for p in check(args.root) if p.block == "quote" or p.line == 0]
    else:
        problems = check(args.root)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0
