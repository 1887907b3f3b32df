"""The documentation runs: every fenced ```python block of README.md and docs/**/*.md is executed, and every
relative link and image path in them points to an existing file.

Each python block runs in a fresh namespace with the repository root as working directory; a failure
names its file and block index (``docs/design/sdh.md[0]``, counted from 0 within the file).

Markers, an HTML comment on the line just before the opening fence:

* ``<!-- doctest: skip (REASON) -->`` — the block is collected but skipped, and REASON is shown;
* ``<!-- doctest: slow -->`` — the block is marked ``slow`` (deselect with ``-m 'not slow'``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])

#: link targets written by other documents that are not in this tree yet (the link is kept, not checked)
PENDING_TARGETS: set[str] = set()

_FENCE = re.compile(r"^(`{3,}|~{3,})\s*([\w+-]*)")
_MARKER = re.compile(r"<!--\s*doctest:\s*(skip|slow)\b\s*(.*?)\s*-->")


def _blocks(path: Path) -> list[tuple[int, str, str | None, str]]:
    """``(first line number, language, marker, marker argument, code)`` per fenced block."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang = m.group(1), m.group(2).lower()
        marker = _MARKER.search(lines[i - 1]) if i > 0 else None
        body, j = [], i + 1
        while j < len(lines) and not lines[j].startswith(fence[0] * len(fence)):
            body.append(lines[j])
            j += 1
        out.append((i + 1, lang, marker.group(1) if marker else None,
                    marker.group(2) if marker else "", "\n".join(body) + "\n"))
        i = j + 1
    return out


def _python_cases():
    cases = []
    for path in DOC_FILES:
        rel = path.relative_to(ROOT).as_posix()
        py = [b for b in _blocks(path) if b[1] in ("python", "py")]
        for k, (line, _, marker, reason, code) in enumerate(py):
            marks = []
            if marker == "skip":
                marks.append(pytest.mark.skip(reason=f"{rel}[{k}] (line {line}): {reason or 'marked skip'}"))
            elif marker == "slow":
                marks.append(pytest.mark.slow)
            cases.append(pytest.param(rel, line, code, id=f"{rel}[{k}]", marks=marks))
    return cases


@pytest.mark.parametrize(("rel", "line", "code"), _python_cases())
def test_python_block_runs(rel, line, code, monkeypatch):
    monkeypatch.chdir(ROOT)
    namespace = {"__name__": "__doc_block__"}
    exec(compile(code + "\n__block_finished__ = True\n", f"{rel}:{line}", "exec"), namespace)  # noqa: S102
    assert namespace.get("__block_finished__") is True, f"{rel}:{line} did not run to its end"


_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HTML_SRC = re.compile(r"""(?:src|href)\s*=\s*["']([^"']+)["']""")


def _links(path: Path) -> list[tuple[int, str]]:
    """``(line number, target)`` of every Markdown link/image and HTML src/href outside code blocks."""
    out, in_code, fence = [], False, ""
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        m = _FENCE.match(line)
        if m and (not in_code or line.startswith(fence)):
            in_code, fence = (not in_code), m.group(1)[0] * len(m.group(1))
            continue
        if in_code:
            continue
        text = re.sub(r"`[^`]*`", "", line)  # inline code is not a link
        out += [(n, t) for t in _LINK.findall(text) + _HTML_SRC.findall(text)]
    return out


def _anchors(path: Path) -> set[str]:
    """GitHub's heading anchors of a Markdown file: lower case, punctuation dropped, spaces to hyphens."""
    seen: dict[str, int] = {}
    out, in_code, fence = set(), False, ""
    for line in path.read_text(encoding="utf-8").splitlines():
        m = _FENCE.match(line)
        if m and (not in_code or line.startswith(fence)):
            in_code, fence = (not in_code), m.group(1)[0] * len(m.group(1))
            continue
        h = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if in_code or not h:
            continue
        slug = re.sub(r"[^\w\- ]", "", h.group(1).strip().lower()).replace(" ", "-")
        k = seen.get(slug, 0)
        seen[slug] = k + 1
        out.add(slug if k == 0 else f"{slug}-{k}")
    return out


@pytest.mark.parametrize("path", DOC_FILES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(path):
    """Every relative link or image points to an existing file, and every #anchor into a Markdown file
    to one of its headings."""
    missing = []
    for n, target in _links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):
            continue  # a URL (http:, mailto:, ...)
        file_part, _, anchor = target.partition("#")
        file_part = file_part.split("?", 1)[0]
        resolved = (path.parent / file_part).resolve() if file_part else path
        rel = os.path.relpath(resolved, ROOT).replace(os.sep, "/")
        if not resolved.exists():
            if rel not in PENDING_TARGETS:
                missing.append(f"line {n}: {target} -> {rel} (no such file)")
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            missing.append(f"line {n}: {target} -> no heading #{anchor} in {rel}")
    assert not missing, f"{path.relative_to(ROOT)} has broken links:\n" + "\n".join(missing)


def test_docs_are_found():
    assert (ROOT / "README.md") in DOC_FILES
    assert any(p.parent.name == "design" for p in DOC_FILES), "docs/design/*.md not found"
