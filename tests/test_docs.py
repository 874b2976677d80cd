"""The documentation site builds without a warning, and its pages stay pages, not diaries.

``mkdocs build --strict`` fails on any warning: a broken link or anchor between pages, a page
missing from the navigation, a docstring mkdocstrings cannot parse.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))

#: The words of how the work was organised, which no page may carry.
PROCESS_WORDS = re.compile(
    r"\bsessions?\b|\bissue [0-9]+|seed 00[0-9]|DESIGN\s§|CONVENTIONS\s§|\[00[0-9]\]|design\.md",
    re.IGNORECASE,
)


def test_the_site_builds_strict_without_a_warning(tmp_path: Path) -> None:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    out = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    log = out.stdout + out.stderr
    warnings = [line for line in log.splitlines() if "WARNING" in line or "ERROR" in line]
    assert out.returncode == 0 and not warnings, log
    for page in PAGES:  # every page became a page of the site
        rel = page.relative_to(DOCS).with_suffix("")
        html = (rel.parent if rel.name == "index" else rel) / "index.html"
        assert (tmp_path / "site" / html).is_file(), f"{page} was not built as {html}"


def test_every_page_is_short_and_tells_what_is_not_how_it_came_to_be() -> None:
    assert len(PAGES) >= 10
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        assert len(text.encode()) < 40_000, f"{page} is {len(text.encode())} bytes"
        hits = [m.group(0) for m in PROCESS_WORDS.finditer(text)]
        assert not hits, f"{page}: {hits}"


def test_every_page_is_in_the_navigation() -> None:
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for page in PAGES:
        assert page.relative_to(DOCS).as_posix() in nav, f"{page} is not in mkdocs.yml's nav"


def test_the_own_data_example_of_getting_started_writes_a_log_the_registry_loads(
    tmp_path: Path, monkeypatch
) -> None:
    from slamkit.datasets import load

    text = (DOCS / "getting-started.md").read_text(encoding="utf-8")
    (example,) = [b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if "Log(" in b]
    monkeypatch.chdir(tmp_path)
    exec(compile(example, "getting-started.md", "exec"), {"__name__": "docs_example"})
    log = load(str(tmp_path / "corridor.npz"))
    assert log.name == "corridor" and len(log.times) == 101 and log.range_only
