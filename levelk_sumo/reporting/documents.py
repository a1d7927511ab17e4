"""The generated sections of README.md and docs/*.md: the only writer of documents.

A section is the text between ``<!-- name:start -->`` and ``<!-- name:end -->``; each one
stands in exactly one page (README.md, docs/*.md or an experiment's README.md), and is rewritten only
by a command given ``--update-readme``.
"""

from __future__ import annotations

import re
from pathlib import Path

from levelk_sumo.errors import ConfigError
from levelk_sumo.resources import CHECKOUT, EXPERIMENTS, in_checkout


def documents(root: Path = CHECKOUT) -> list[Path]:
    """The pages that may hold generated sections: README.md, docs/*.md and each experiment's README.md."""
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    pages += sorted((root / EXPERIMENTS).glob("*/README.md"))
    return [p for p in pages if p.is_file()]


_START = re.compile(r"<!-- ([\w.-]+):start -->")


def section_names(text: str) -> list[str]:
    """The names of the generated sections in a page's ``text``, in order."""
    return _START.findall(text)


def _pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- {re.escape(name)}:start -->\n).*?(<!-- {re.escape(name)}:end -->)", re.S)


def section_page(name: str, root: Path = CHECKOUT) -> Path | None:
    """The page holding section ``name``, or None."""
    for page in documents(root):
        if _pattern(name).search(page.read_text()):
            return page
    return None


def read_section(name: str, root: Path = CHECKOUT) -> str | None:
    """The current body of section ``name`` (without its markers), or None."""
    page = section_page(name, root)
    if page is None:
        return None
    return _pattern(name).search(page.read_text()).group(0).split("\n", 1)[1].rsplit("\n", 1)[0]


def replace_section(name: str, body: str, root: Path = CHECKOUT, say=print) -> Path | None:
    """Write ``body`` into section ``name`` of whichever page holds it; the page, or None if none does."""
    if root == CHECKOUT and not in_checkout():
        raise ConfigError(
            "--update-readme writes the repository's README.md and docs/: run it from a checkout"
        )
    page = section_page(name, root)
    if page is None:
        return None
    text = page.read_text()
    page.write_text(_pattern(name).sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(2), text))
    say(f"updated {page.relative_to(root) if page.is_relative_to(root) else page} ({name} section)")
    return page
